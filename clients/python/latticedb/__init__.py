"""Python client of the latticedb prediction daemon (`latticedb serve`).

    import latticedb
    client = latticedb.Client("grasp-2d-12")
    p = client.predict([0.01, 0.005])        # metres, as the database's axes say
    print(p.success, p.margin_lattice_units, p.e_y)

Requests travel over iceoryx2 shared memory (the official PyPI binding); the wire types are
ctypes mirrors of the Rust ones (`latticedb.wire`).
"""

import ctypes
import time
from dataclasses import dataclass

import iceoryx2 as iox2
import numpy as np

from . import wire

__all__ = ["Client", "DaemonError", "NotServed", "Prediction", "Info", "Probability", "wire"]


class DaemonError(RuntimeError):
    """The daemon refused a request; `status` is the wire status code."""

    def __init__(self, status):
        self.status = status
        super().__init__(f"the daemon refused the request: {wire.STATUS.get(status, status)}")


class NotServed(RuntimeError):
    """No daemon serves the database."""


@dataclass
class Info:
    subtask: str
    dims: int
    output_dims: int
    directions: int
    samples: int
    scales: np.ndarray
    epsilon_lattice_units: float
    max_radius_lattice_units: float
    generation: int


@dataclass
class Prediction:
    known: bool
    success: bool
    success_conservative: bool
    success_interpolated: float
    radius_lattice_units: float
    boundary_radius_lattice_units: float
    margin_lattice_units: float
    cell: int
    e_y: np.ndarray
    generation: int


@dataclass
class Probability:
    probability: float
    standard_error: float
    mass_beyond: float
    samples: int
    generation: int


def _check(header):
    if header.status != 0:
        raise DaemonError(header.status)


class Client:
    """A connection to one database served by `latticedb serve` (name = the file's stem)."""

    def __init__(self, name, timeout_s=2.0):
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        self.name = name
        self.timeout_s = timeout_s
        started = time.monotonic()
        probe = 0.25
        # A daemon that is starting (or cleaning up after a killed predecessor) creates and
        # removes services while we open them; ports on a killed daemon's stale services never
        # get an answer. So: retry the whole connection, probing with `info`, each probe twice
        # as patient as the last, until the timeout.
        while True:
            try:
                self._open(min(probe, max(timeout_s - (time.monotonic() - started), 0.001)))
                return
            except (Exception, TimeoutError) as e:  # the binding raises its own open errors
                if time.monotonic() - started > timeout_s:
                    raise NotServed(
                        f"no latticedb daemon serves {name!r} (waited {timeout_s} s); "
                        "start one with `latticedb serve`"
                    ) from e
                probe *= 2
                time.sleep(0.01)

    def _open(self, probe_s):
        self._node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
        self._predict = (
            self._service("predict", wire.PredictRequest, wire.PredictResponse)
            .client_builder()
            .create()
        )
        self._info = (
            self._service("info", wire.InfoRequest, wire.InfoResponse).client_builder().create()
        )
        self._probability = (
            self._service("probability", wire.ProbabilityRequest, wire.ProbabilityResponse)
            .client_builder()
            .create()
        )
        self._doorbell = self._notifier("doorbell")
        self._doorbell_probability = self._notifier("doorbell-probability")
        self.dims = self.info(probe_s).dims

    def _service_name(self, kind):
        return iox2.ServiceName.new(f"latticedb/{self.name}/{kind}")

    def _service(self, kind, request, response):
        return (
            self._node.service_builder(self._service_name(kind))
            .request_response(request, response)
            .open()
        )

    def _notifier(self, kind):
        service = self._node.service_builder(self._service_name(kind)).event().open()
        return service.notifier_builder().create()

    def _call(self, port, doorbell, request, timeout_s):
        pending = port.send_copy(request)
        doorbell.notify()
        deadline = time.monotonic() + timeout_s
        while True:
            response = pending.receive()
            if response is not None:
                return response.payload().contents
            if time.monotonic() > deadline:
                raise TimeoutError(f"the daemon did not answer within {timeout_s} s")

    def info(self, timeout_s=None):
        """The database's description."""
        r = self._call(
            self._info,
            self._doorbell,
            wire.InfoRequest(layout_version=wire.LAYOUT_VERSION, reserved=0),
            self.timeout_s if timeout_s is None else timeout_s,
        )
        _check(r.header)
        dims = min(r.dims, wire.MAX_DIMS)
        name = bytes(r.subtask).split(b"\0", 1)[0].decode("utf-8", "replace")
        return Info(
            subtask=name,
            dims=dims,
            output_dims=r.output_dims,
            directions=r.directions,
            samples=r.samples,
            scales=np.array(r.scales[:dims]),
            epsilon_lattice_units=r.epsilon_lattice_units,
            max_radius_lattice_units=r.max_radius_lattice_units,
            generation=r.header.generation,
        )

    def predict(self, error):
        """The prediction for one input error (physical units, K values)."""
        e = np.asarray(error, dtype=np.float64).ravel()
        if e.size > wire.MAX_DIMS:
            raise ValueError(f"{e.size} coordinates; at most {wire.MAX_DIMS} fit a request")
        request = wire.PredictRequest(layout_version=wire.LAYOUT_VERSION, dims=e.size)
        for i, v in enumerate(e):
            request.error[i] = v
        r = self._call(self._predict, self._doorbell, request, self.timeout_s)
        _check(r.header)
        m = min(r.output_dims, wire.MAX_OUTPUTS)
        return Prediction(
            known=bool(r.known),
            success=bool(r.success),
            success_conservative=bool(r.success_conservative),
            success_interpolated=r.success_interpolated,
            radius_lattice_units=r.radius_lattice_units,
            boundary_radius_lattice_units=r.boundary_radius_lattice_units,
            margin_lattice_units=r.margin_lattice_units,
            cell=r.cell,
            e_y=np.array(r.e_y[:m]),
            generation=r.header.generation,
        )

    def predict_many(self, errors):
        """Predictions for an (n, K) array of errors, one round trip each."""
        return [self.predict(e) for e in np.atleast_2d(np.asarray(errors, dtype=np.float64))]

    def success_probability(self, mean, covariance, samples=1 << 16, directional=False, seed=0):
        """Success probability for a Gaussian error density (physical units)."""
        mean = np.asarray(mean, dtype=np.float64).ravel()
        cov = np.asarray(covariance, dtype=np.float64)
        k = mean.size
        if cov.shape != (k, k):
            raise ValueError(f"a {k}-dimensional mean needs a {k}x{k} covariance")
        request = wire.ProbabilityRequest(
            layout_version=wire.LAYOUT_VERSION,
            dims=k,
            density=0,
            estimator=1 if directional else 0,
            verdict=0,
            seed=seed,
            samples=samples,
        )
        for i in range(k):
            request.mean[i] = mean[i]
        for i, v in enumerate(cov.ravel()):
            request.covariance[i] = v
        r = self._call(
            self._probability, self._doorbell_probability, request, max(self.timeout_s, 10.0)
        )
        _check(r.header)
        return Probability(
            probability=r.probability,
            standard_error=r.standard_error,
            mass_beyond=r.mass_beyond,
            samples=r.samples,
            generation=r.header.generation,
        )
