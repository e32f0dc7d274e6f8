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

__all__ = [
    "Client",
    "DaemonError",
    "NotServed",
    "Prediction",
    "Predictions",
    "Info",
    "Probability",
    "wire",
]

# numpy views of the wire types, for reading and writing slices in shared memory in place.
_PREDICT_REQUEST = np.dtype(wire.PredictRequest)
_PREDICT_RESPONSE = np.dtype(wire.PredictResponse)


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
    simulations: int
    scales: np.ndarray
    epsilon_lattice_units: float
    max_radius_lattice_units: float
    default_verdict: str  # the verdict `Prediction.success` carries ("cautious")
    default_probability_verdict: str  # what probabilities integrate by default ("boundary")
    generation: int


@dataclass
class Prediction:
    known: bool
    success: bool  # the default verdict: the cautious one (corners read at r sqrt(sum w))
    success_boundary: bool  # the unbiased boundary (corners read at the error's own radius)
    success_conservative: bool
    success_optimistic: bool
    success_interpolated: float  # indicator at the corner radius (NaN beyond the ball)
    radius_lattice_units: float
    boundary_radius_lattice_units: float
    margin_lattice_units: float
    unbiased_boundary_radius_lattice_units: float
    conservative_boundary_radius_lattice_units: float
    e_y_extrapolated: bool
    cell: int
    e_y: np.ndarray
    generation: int


@dataclass
class Predictions:
    """Predictions for n errors (`predict_batch`), one numpy array per field."""

    known: np.ndarray
    success: np.ndarray
    success_boundary: np.ndarray
    success_conservative: np.ndarray
    success_optimistic: np.ndarray
    success_interpolated: np.ndarray
    radius_lattice_units: np.ndarray
    boundary_radius_lattice_units: np.ndarray
    margin_lattice_units: np.ndarray
    unbiased_boundary_radius_lattice_units: np.ndarray
    conservative_boundary_radius_lattice_units: np.ndarray
    e_y_extrapolated: np.ndarray
    cell: np.ndarray
    e_y: np.ndarray  # (n, M)
    generation: int

    def __len__(self):
        return len(self.known)


@dataclass
class Probability:
    probability: float
    standard_error: float  # of the estimator
    probability_conservative: float  # the bracket the representation allows: low end
    probability_optimistic: float  # high end
    mass_beyond: float
    samples: int
    generation: int


def _verdict_name(code):
    return {v: k for k, v in wire.VERDICT.items()}.get(code, str(code))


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
        self._batch = (
            self._service(
                "batch", iox2.Slice[wire.PredictRequest], iox2.Slice[wire.PredictResponse]
            )
            .client_builder()
            .initial_max_slice_len(64)
            .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)
            .create()
        )
        self._empirical = (
            self._node.service_builder(self._service_name("probability-empirical"))
            .request_response(iox2.Slice[ctypes.c_double], wire.ProbabilityResponse)
            .request_header(wire.EmpiricalRequest)
            .open()
            .client_builder()
            .initial_max_slice_len(1024)
            .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)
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
        return self._wait(port.send_copy(request), doorbell, timeout_s).payload().contents

    @staticmethod
    def _wait(pending, doorbell, timeout_s):
        doorbell.notify()
        deadline = time.monotonic() + timeout_s
        while True:
            response = pending.receive()
            if response is not None:
                return response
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
            simulations=r.simulations,
            scales=np.array(r.scales[:dims]),
            epsilon_lattice_units=r.epsilon_lattice_units,
            max_radius_lattice_units=r.max_radius_lattice_units,
            default_verdict=_verdict_name(r.default_verdict),
            default_probability_verdict=_verdict_name(r.default_probability_verdict),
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
        )

    def predict_batch(self, errors):
        """Predictions for an (n, K) array of errors in one round trip (physical units).

        The requests are written straight into shared memory and the responses read from it;
        the result holds one numpy array per field (`Predictions`)."""
        e = np.atleast_2d(np.asarray(errors, dtype=np.float64))
        n, k = e.shape
        if n == 0:
            raise ValueError("an empty batch")
        if k > wire.MAX_DIMS:
            raise ValueError(f"{k} coordinates; at most {wire.MAX_DIMS} fit a request")
        loan = self._batch.loan_slice_uninit(n)
        requests = np.frombuffer(
            (ctypes.c_char * (n * _PREDICT_REQUEST.itemsize)).from_address(
                loan.payload().as_ptr()
            ),
            dtype=_PREDICT_REQUEST,
        )
        requests["layout_version"] = wire.LAYOUT_VERSION
        requests["dims"] = k
        requests["error"] = 0.0
        requests["error"][:, :k] = e
        del requests
        response = self._wait(loan.assume_init().send(), self._doorbell, self.timeout_s)
        items = response.payload()
        # The 0.10 binding's Slice.len() counts bytes, not elements (loans count elements).
        r = np.frombuffer(
            (ctypes.c_char * items.len()).from_address(items.as_ptr()), dtype=_PREDICT_RESPONSE
        ).copy()
        del response
        status = r["header"]["status"]
        if len(r) != n or np.any(status != 0):
            raise DaemonError(int(status[status != 0][0]) if np.any(status != 0) else 8)
        m = int(min(r["output_dims"][0], wire.MAX_OUTPUTS))
        return Predictions(
            known=r["known"].astype(bool),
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
            generation=int(r["header"]["generation"][0]),
        )

    def success_probability_empirical(self, samples, verdict="boundary", criterion=None):
        """Success probability of an empirical error set: an (n, K) array (physical units),
        e.g. measured pose errors. The fraction predicted successful under `verdict` (a key of
        `wire.VERDICT`); samples beyond the sampled radius are reported in `mass_beyond`.
        `criterion` is a `wire.Criterion` (default: the one recorded at build time)."""
        x = np.ascontiguousarray(np.atleast_2d(np.asarray(samples, dtype=np.float64)))
        n, k = x.shape
        if n == 0:
            raise ValueError("an empty sample set")
        loan = self._empirical.loan_slice_uninit(n * k)
        header = loan.user_header().contents
        header.layout_version = wire.LAYOUT_VERSION
        header.dims = k
        header.verdict = wire.VERDICT[verdict]
        header.reserved = 0
        if criterion is not None:
            header.criterion = criterion
        ctypes.memmove(loan.payload().as_ptr(), x.ctypes.data, x.nbytes)
        response = self._wait(
            loan.assume_init().send(), self._doorbell_probability, max(self.timeout_s, 10.0)
        )
        return self._probability_result(response.payload().contents)

    def success_probability(
        self, mean, covariance, samples=1 << 16, directional=False, seed=0, verdict="boundary"
    ):
        """Success probability for a Gaussian error density (physical units), with the
        bracket the representation allows (`probability_conservative`,
        `probability_optimistic`)."""
        mean = np.asarray(mean, dtype=np.float64).ravel()
        cov = np.asarray(covariance, dtype=np.float64)
        k = mean.size
        if cov.shape != (k, k):
            raise ValueError(f"a {k}-dimensional mean needs a {k}x{k} covariance")
        request = wire.ProbabilityRequest(
            layout_version=wire.LAYOUT_VERSION,
            dims=k,
            density=wire.DENSITY["gaussian"],
            estimator=wire.ESTIMATOR["directional" if directional else "qmc"],
            verdict=wire.VERDICT[verdict],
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
        return self._probability_result(r)

    @staticmethod
    def _probability_result(r):
        _check(r.header)
        return Probability(
            probability=r.probability,
            standard_error=r.standard_error,
            probability_conservative=r.probability_conservative,
            probability_optimistic=r.probability_optimistic,
            mass_beyond=r.mass_beyond,
            samples=r.samples,
            generation=r.header.generation,
        )
