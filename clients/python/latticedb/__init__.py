"""Python client of the latticedb prediction daemon (`latticedb serve`).

    import latticedb
    client = latticedb.Client("grasp-2d-12")
    p = client.predict([0.01, 0.005])        # metres, as the database's axes say
    print(p.success, p.margin_lattice_units, p.e_y)

Requests travel over iceoryx2 shared memory (the official PyPI binding); the wire types are
ctypes mirrors of the Rust ones (`latticedb.wire`).

Every answer is a round trip to the daemon: this package has no local mode (the Rust
`latticedb::local::LocalClient` predicts in its own process on the snapshot the daemon
publishes; a Python one would need the prediction code as a native module, which this
package does not build). A round trip costs a few microseconds, about the time of Python's own
call overhead for one prediction; batches (`predict_batch`) amortise it.
"""

import ctypes
import time

import iceoryx2 as iox2
import numpy as np

from . import wire
from ._answers import Info, Prediction, Predictions, Probability
from ._errors import DaemonError, Full, MissingService, NotServed, check_status
from ._probabilities import _Probabilities

__all__ = [
    "Client",
    "DaemonError",
    "NotServed",
    "Full",
    "MissingService",
    "Prediction",
    "Predictions",
    "Info",
    "Probability",
    "wire",
]

# numpy views of the wire types, for reading and writing them in shared memory in place.
_PREDICT_REQUEST = np.dtype(wire.PredictRequest)
_PREDICT_RESPONSE = np.dtype(wire.PredictResponse)

# How long a cheap request may go unanswered before the client asks whether its daemon still
# runs: if so (an overloaded host) it keeps its connection, and its place, and waits on; if not
# (a restarted daemon) it tries a fresh connection and sends the request once more. The longest
# pause between connection attempts.
RESEND_AFTER_S = 1.5
MAX_BACKOFF_S = 0.2
# Batch requests one `predict_batch` keeps in flight at once (the daemon admits 4 per client
# and service by default): with two, the daemon computes the next while this client reads an
# answer and writes the request after. And the pause between two polls for a batch's answer:
# the daemon computes a batch on every core, and a client that polls without pause takes one
# of them.
BATCHES_IN_FLIGHT = 2
BATCH_POLL_PAUSE_S = 2e-5
# A waiting call polls without pause for BUSY_POLL_S (a predict is answered well within it),
# then pauses a sixteenth of the time it has waited, between the batch pause and
# MAX_POLL_PAUSE_S: every wake-up takes a core from the daemon's workers for a while, and a
# probability request computes for tens to hundreds of milliseconds: a pause that grows with
# the wait leaves the workers their cores, and the answer is still noticed within about 6 % of
# the time it took. The Rust client does the same (`poll_pause`).
BUSY_POLL_S = 2e-3
MAX_POLL_PAUSE_S = 1e-3
# The node name of the daemon's serving nodes (latticedb_ipc_types::DAEMON_NODE_NAME).
DAEMON_NODE_NAME = "latticedb-daemon"


def _variant(error):
    """The variant name of an iceoryx2 binding exception ("DoesNotExist", ...)."""
    return error.args[0] if error.args else ""


class _Retry(Exception):
    """A connection attempt found nothing final: no daemon yet, stale services, a daemon
    starting."""


class Client(_Probabilities):
    """A connection to one database served by `latticedb serve` (name = the file's stem)."""

    def __init__(self, name, timeout_s=2.0):
        """Connects to database `name`, waiting up to `timeout_s` for a daemon. Only the
        `info` service is opened here (the admission ticket: a daemon full at its client limit
        raises `Full` at once); the others are opened when first used."""
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        self.name = name
        self.timeout_s = timeout_s
        self._open_within(timeout_s)

    def _open_within(self, timeout_s):
        started = time.monotonic()
        pause, probe = 0.005, 0.25
        while True:
            left = max(timeout_s - (time.monotonic() - started), 0.001)
            try:
                self._open(min(probe, left), started + timeout_s)
                return
            except _Retry as why:
                if time.monotonic() - started >= timeout_s:
                    raise NotServed(
                        f"no latticedb daemon serves {self.name!r} (waited {timeout_s} s; "
                        f"{why}); start one with `latticedb serve`"
                    ) from None
                time.sleep(min(pause, max(timeout_s - (time.monotonic() - started), 0)))
                pause, probe = min(pause * 2, MAX_BACKOFF_S), min(probe * 2, 1.0)

    def _open(self, probe_s, deadline):
        """Opens a connection and probes it with `info`. A probe unanswered while a daemon
        node of the service is alive (an overloaded host) is sent again on the same connection
        until `deadline`, so an admitted client keeps its place."""
        self._ports = {}
        self._daemon_nodes = set()
        self._node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
        try:
            service = self._service("info", wire.InfoRequest, wire.InfoResponse)
        except iox2.RequestResponseOpenError as e:
            if _variant(e) == "ExceedsMaxNumberOfNodes":
                raise Full(self.name, 0) from None
            if _variant(e) in ("IncompatibleRequestOrResponseType", "IncompatibleMessagingPattern"):
                raise MissingService(
                    f"the daemon serving {self.name!r} has another wire layout than this "
                    f"client's (version {wire.LAYOUT_VERSION}): {_variant(e)}"
                ) from None
            raise _Retry(_variant(e)) from None
        self._info_service = service
        try:
            self._info = service.client_builder().create()
        except iox2.ClientCreateError as e:
            if _variant(e) == "ExceedsMaxSupportedClients":
                raise Full(self.name, service.static_config.max_clients) from None
            raise _Retry(_variant(e)) from None
        try:
            self._doorbell = self._notifier("doorbell")
        except (iox2.EventOpenError, iox2.NotifierCreateError) as e:
            raise _Retry(f"doorbell: {_variant(e)}") from None
        self._doorbell_probability = None
        while True:
            try:
                self.dims = self.info(probe_s).dims
                self._daemon_nodes = self._live_daemon_nodes()
                return
            except TimeoutError:
                if not self._live_daemon_nodes():
                    raise _Retry(
                        "services found, but no daemon answered (stale ones of a killed daemon, "
                        "or one still starting)"
                    ) from None
                left = deadline - time.monotonic()
                if left <= 0:
                    raise _Retry(
                        "its daemon is running but answered nothing (an overloaded host?)"
                    ) from None
                probe_s = min(probe_s * 2, 1.0, left)

    def _live_daemon_nodes(self):
        """The ids of the live daemon nodes among the info service's nodes."""
        live = set()
        for state in self._info_service.nodes:
            if not isinstance(state, iox2.NodeState.Alive):
                continue
            view = state._0
            details = view.details
            if details is not None and details.name.as_str() == DAEMON_NODE_NAME:
                live.add(str(view.id))
        return live

    def _daemon_alive(self):
        """Whether a daemon node that was there when this connection was opened still runs
        (a daemon killed and restarted is another node: a request sent to the old one is
        lost)."""
        return bool(self._daemon_nodes & self._live_daemon_nodes())

    def _service_name(self, kind):
        return iox2.ServiceName.new(f"latticedb/{self.name}/{kind}")

    def _service(self, kind, request, response):
        return (
            self._node.service_builder(self._service_name(kind))
            .request_response(request, response)
            .open()
        )

    def _port(self, kind, request, response, configure=lambda b: b):
        """The client port of `kind`, opened on first use."""
        port = self._ports.get(kind)
        if port is not None:
            return port
        try:
            service = self._service(kind, request, response)
        except iox2.RequestResponseOpenError as e:
            if _variant(e) == "ExceedsMaxNumberOfNodes":
                raise Full(self.name, 0) from None
            raise MissingService(
                f"the daemon serving {self.name!r} has no usable {kind} service ({_variant(e)})"
            ) from None
        try:
            port = configure(service.client_builder()).create()
        except iox2.ClientCreateError as e:
            if _variant(e) == "ExceedsMaxSupportedClients":
                raise Full(self.name, service.static_config.max_clients) from None
            raise MissingService(
                f"the daemon serving {self.name!r} has no usable {kind} service ({_variant(e)})"
            ) from None
        self._ports[kind] = port
        return port

    def _notifier(self, kind):
        service = self._node.service_builder(self._service_name(kind)).event().open()
        return service.notifier_builder().create()

    def _probability_bell(self):
        if self._doorbell_probability is None:
            self._doorbell_probability = self._notifier("doorbell-probability")
        return self._doorbell_probability

    def _request(self, send, timeout_s, resend_after_s=RESEND_AFTER_S):
        """Sends with `send()` (which returns a pending response and rings the doorbell) and
        waits (`_answer`); if the daemon it went to is gone, opens a fresh connection (a
        restarted daemon) and sends once more there."""
        response = self._answer(send(), timeout_s, resend_after_s)
        if response is not None:
            return response
        left = timeout_s - resend_after_s
        self._open_within(left)
        return self._wait(send(), left)

    def _answer(self, pending, timeout_s, resend_after_s=RESEND_AFTER_S, sleep_s=0.0):
        """The response to `pending`. Unanswered after `resend_after_s`, but the daemon it
        went to still runs (an overloaded host): keeps the connection, its place and its
        request, and waits on until `timeout_s`. None if that daemon is gone (a restart is the
        likely cause: the caller reconnects)."""
        try:
            return self._wait(pending, min(resend_after_s, timeout_s), sleep_s)
        except TimeoutError:
            if resend_after_s >= timeout_s:
                raise
        if self._daemon_alive():
            return self._wait(pending, timeout_s - resend_after_s, sleep_s)
        return None

    @staticmethod
    def _wait(pending, timeout_s, sleep_s=0.0):
        """The response of `pending`, polled until `timeout_s`: without pause for
        `BUSY_POLL_S` unless `sleep_s` is given (a batch: the daemon computes on every core
        meanwhile), then with pauses that grow with the wait (a sixteenth of it, between
        `sleep_s` or `BATCH_POLL_PAUSE_S` and `MAX_POLL_PAUSE_S`)."""
        started = time.monotonic()
        deadline = started + timeout_s
        while True:
            response = pending.receive()
            if response is not None:
                return response
            now = time.monotonic()
            waited = now - started
            if sleep_s or waited > BUSY_POLL_S:
                time.sleep(min(max(waited / 16, sleep_s, BATCH_POLL_PAUSE_S), MAX_POLL_PAUSE_S))
            if now > deadline:
                raise TimeoutError(f"the daemon did not answer within {timeout_s} s")

    def _send_copy(self, port_kind, request_type, response_type, value, bell=None):
        def send():
            pending = self._port(port_kind, request_type, response_type).send_copy(value)
            (bell() if bell else self._doorbell).notify()
            return pending

        return send

    def info(self, timeout_s=None):
        """The database's description."""
        request = wire.InfoRequest(layout_version=wire.LAYOUT_VERSION, reserved=0)

        def send():
            pending = self._info.send_copy(request)
            self._doorbell.notify()
            return pending

        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        r = self._wait(send(), timeout_s).payload().contents
        check_status(r.header)
        dims = min(r.dims, wire.MAX_DIMS)
        name = bytes(r.subtask).split(b"\0", 1)[0].decode("utf-8", "replace")
        return Info(
            subtask=name,
            dims=dims,
            output_dims=r.output_dims,
            directions=r.directions,
            samples=r.samples,
            simulations=r.simulations,
            scales=np.array(r.scales[:dims]),
            epsilon_lattice_units=r.epsilon_lattice_units,
            max_radius_lattice_units=r.max_radius_lattice_units,
            default_verdict=wire.verdict_name(r.default_verdict),
            default_probability_verdict=wire.verdict_name(r.default_probability_verdict),
            generation=r.header.generation,
            instance=r.header.instance,
        )

    def predict(self, error, verdict="cautious"):
        """The prediction for one input error (physical units, K values); `success` answers
        `verdict` (a key of `wire.VERDICT`; the boundary flags are always filled)."""
        e = np.asarray(error, dtype=np.float64).ravel()
        if e.size > wire.MAX_DIMS:
            raise ValueError(f"{e.size} coordinates; at most {wire.MAX_DIMS} fit a request")
        request = wire.PredictRequest(
            layout_version=wire.LAYOUT_VERSION, dims=e.size, verdict=wire.verdict_code(verdict)
        )
        for i, v in enumerate(e):
            request.error[i] = v
        send = self._send_copy("predict", wire.PredictRequest, wire.PredictResponse, request)
        r = self._request(send, self.timeout_s).payload().contents
        check_status(r.header)
        m = min(r.output_dims, wire.MAX_OUTPUTS)
        return Prediction(
            known=bool(r.known),
            verdict=wire.verdict_name(r.verdict),
            success=bool(r.success),
            success_boundary=bool(r.success_boundary),
            success_conservative=bool(r.success_conservative),
            success_optimistic=bool(r.success_optimistic),
            success_interpolated=r.success_interpolated,
            radius_lattice_units=r.radius_lattice_units,
            boundary_radius_lattice_units=r.boundary_radius_lattice_units,
            margin_lattice_units=r.margin_lattice_units,
            unbiased_boundary_radius_lattice_units=r.unbiased_boundary_radius_lattice_units,
            conservative_boundary_radius_lattice_units=r.conservative_boundary_radius_lattice_units,
            e_y_extrapolated=bool(r.e_y_extrapolated),
            cell=r.cell,
            e_y=np.array(r.e_y[:m]),
            generation=r.header.generation,
            instance=r.header.instance,
        )

    def predict_batch(self, errors, verdict="cautious"):
        """Predictions for an (n, K) array of errors (physical units), sent as requests of up
        to `wire.BATCH_CAPACITY` errors each, `BATCHES_IN_FLIGHT` of them in flight at once
        (so that the daemon computes the next while this client reads an answer; one at a
        time where the daemon admits only one). A request unanswered after `RESEND_AFTER_S`
        is waited for as a single one is, and the rest of the batch then goes one at a time.

        The requests are written straight into shared memory and the responses read from it;
        the result holds one numpy array per field (`Predictions`); `success` answers
        `verdict`."""
        code = wire.verdict_code(verdict)
        e = np.atleast_2d(np.asarray(errors, dtype=np.float64))
        n, k = e.shape
        if n == 0:
            raise ValueError("an empty batch")
        if k > wire.MAX_DIMS:
            raise ValueError(f"{k} coordinates; at most {wire.MAX_DIMS} fit a request")
        chunks = [
            e[start : start + wire.BATCH_CAPACITY] for start in range(0, n, wire.BATCH_CAPACITY)
        ]

        def sender(chunk):
            def send():
                port = self._port("batch", wire.BatchRequest, iox2.Slice[wire.PredictResponse])
                loan = port.loan_uninit()
                base = ctypes.addressof(loan.payload().contents)
                head = wire.BatchRequest.from_address(base)
                head.layout_version = wire.LAYOUT_VERSION
                head.count = len(chunk)
                requests = np.frombuffer(
                    (ctypes.c_char * (len(chunk) * _PREDICT_REQUEST.itemsize)).from_address(
                        base + wire.BatchRequest.requests.offset
                    ),
                    dtype=_PREDICT_REQUEST,
                )
                requests["layout_version"] = wire.LAYOUT_VERSION
                requests["dims"] = k
                requests["verdict"] = code
                requests["reserved"] = 0
                requests["error"] = 0.0
                requests["error"][:, :k] = chunk
                del requests, head
                pending = loan.assume_init().send()
                self._doorbell.notify()
                return pending

            return send

        # The answers, copied once from shared memory into their rows (not copied out per
        # request and then concatenated, which would copy them twice).
        r = np.empty(n, dtype=_PREDICT_RESPONSE)

        def take(response, index):
            chunk = chunks[index]
            items = response.payload()
            # The 0.10 binding's Slice.len() counts bytes, not elements (loans count elements).
            got = np.frombuffer(
                (ctypes.c_char * items.len()).from_address(items.as_ptr()),
                dtype=_PREDICT_RESPONSE,
            )
            status = got["header"]["status"]
            if len(got) != len(chunk) or np.any(status != 0):
                raise DaemonError(int(status[status != 0][0]) if np.any(status != 0) else 8)
            start = index * wire.BATCH_CAPACITY
            r[start : start + len(chunk)] = got

        answered = 0
        pending = []
        sent, in_flight = 0, BATCHES_IN_FLIGHT
        while answered < len(chunks):
            while sent < len(chunks) and len(pending) < in_flight:
                try:
                    pending.append(sender(chunks[sent])())
                    sent += 1
                except Exception:
                    # A daemon that admits fewer requests in flight: fewer. Any other cause
                    # fails again once nothing is in flight, and is raised then.
                    if not pending:
                        raise
                    in_flight = len(pending)
            response = self._answer(pending[0], self.timeout_s, sleep_s=BATCH_POLL_PAUSE_S)
            if response is None:
                # A daemon that is gone: the rest goes to a fresh connection.
                del pending
                self._open_within(self.timeout_s - RESEND_AFTER_S)
                for index in range(answered, len(chunks)):
                    response = self._request(sender(chunks[index]), self.timeout_s)
                    take(response, index)
                    del response
                break
            take(response, answered)
            del response
            pending.pop(0)
            answered += 1
        m = int(min(r["output_dims"][0], wire.MAX_OUTPUTS))
        return Predictions(
            known=r["known"].astype(bool),
            verdict=verdict,
            success=r["success"].astype(bool),
            success_boundary=r["success_boundary"].astype(bool),
            success_conservative=r["success_conservative"].astype(bool),
            success_optimistic=r["success_optimistic"].astype(bool),
            success_interpolated=r["success_interpolated"],
            radius_lattice_units=r["radius_lattice_units"],
            boundary_radius_lattice_units=r["boundary_radius_lattice_units"],
            margin_lattice_units=r["margin_lattice_units"],
            unbiased_boundary_radius_lattice_units=r["unbiased_boundary_radius_lattice_units"],
            conservative_boundary_radius_lattice_units=r[
                "conservative_boundary_radius_lattice_units"
            ],
            e_y_extrapolated=r["e_y_extrapolated"].astype(bool),
            cell=r["cell"],
            e_y=r["e_y"][:, :m],
            generation=int(r["header"]["generation"][-1]),
            instance=int(r["header"]["instance"][-1]),
        )
