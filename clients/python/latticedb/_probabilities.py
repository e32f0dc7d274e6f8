"""Success probabilities asked of the daemon: a Gaussian (to a sample count or a standard
error), a Gaussian mixture, and a measured or weighted particle set in chunks. A part of
`latticedb.Client` (its methods use the client's ports and waiting)."""

import ctypes

import numpy as np

from . import wire
from ._answers import Probability
from ._errors import check_status


class _Probabilities:
    def success_probability_empirical(self, samples, verdict="smooth", criterion=None, weights=None):
        """Success probability of an empirical error set: an (n, K) array (physical units),
        e.g. measured pose errors. The fraction predicted successful under `verdict` (a key of
        `wire.VERDICT`); samples beyond the sampled radius are reported in `mass_beyond`.
        `criterion` is a `wire.Criterion` (default: the one recorded at build time). Sent in
        chunks of `wire.EMPIRICAL_CAPACITY` values, whose answers are combined exactly.

        With `weights` (n finite, non-negative values, not all 0) it is a weighted particle set
        (a particle filter's estimate): the weighted fraction, chunks combined by their sums of
        weights, the standard error that of the set's effective size (sum w)^2 / sum w^2."""
        x = np.ascontiguousarray(np.atleast_2d(np.asarray(samples, dtype=np.float64)))
        n, k = x.shape
        if n == 0:
            raise ValueError("an empty sample set")
        if weights is not None:
            w = np.asarray(weights, dtype=np.float64).ravel()
            if w.size != n:
                raise ValueError(f"{n} particles need {n} weights (got {w.size})")
            if not np.all(np.isfinite(w)) or np.any(w < 0):
                raise ValueError("particle weights must be finite and not negative")
            if w.max() == 0:
                raise ValueError("every particle weight is 0")
            if not np.all(np.isfinite(x)):
                raise ValueError("a particle's coordinates must be finite")
            w = w / w.max()
            # Particles of weight 0 count for nothing: not sent (no chunk is then all zeros).
            x = np.ascontiguousarray(np.hstack([x, w[:, None]])[w > 0])
        row = x.shape[1]
        per = max(wire.EMPIRICAL_CAPACITY // row, 1)
        parts = []  # (rows, weight sum, the four fractions)
        generation, instance = 0, 0
        for start in range(0, len(x), per):
            chunk = np.ascontiguousarray(x[start : start + per])

            def send(chunk=chunk):
                port = self._port(
                    "probability-empirical", wire.EmpiricalRequest, wire.ProbabilityResponse
                )
                loan = port.loan_uninit()
                request = loan.payload().contents
                request.layout_version = wire.LAYOUT_VERSION
                request.dims = k
                request.verdict = wire.verdict_code(verdict)
                request.samples = len(chunk)
                request.weighted = 0 if weights is None else 1
                request.reserved = 0
                request.criterion = criterion if criterion is not None else wire.Criterion()
                ctypes.memmove(
                    ctypes.addressof(request) + wire.EmpiricalRequest.values.offset,
                    chunk.ctypes.data,
                    chunk.nbytes,
                )
                del request
                pending = loan.assume_init().send()
                self._probability_bell().notify()
                return pending

            t = max(self.timeout_s, 10.0)
            r = self._request(send, t, resend_after_s=t).payload().contents
            check_status(r.header)
            fractions = np.array(
                [r.probability, r.probability_conservative, r.probability_optimistic, r.mass_beyond]
            )
            total = len(chunk) if weights is None else float(chunk[:, k].sum())
            parts.append((len(chunk), total, fractions))
            generation = r.header.generation
            instance = r.header.instance
        if weights is None:
            # Counts recovered from each chunk's fractions: exact.
            p = sum(np.round(f * m) for m, _, f in parts) / n
            effective = n
        elif len(parts) == 1:
            p = parts[0][2]
            effective = w.sum() ** 2 / (w * w).sum()
        else:
            p = sum(total * f for _, total, f in parts) / sum(total for _, total, _ in parts)
            effective = w.sum() ** 2 / (w * w).sum()
        return Probability(
            probability=p[0],
            standard_error=float(np.sqrt(p[0] * (1 - p[0]) / effective)),
            probability_conservative=p[1],
            probability_optimistic=p[2],
            mass_beyond=p[3],
            samples=n,
            generation=generation,
            instance=instance,
        )

    def success_probability(
        self,
        mean,
        covariance,
        samples=1 << 16,
        directional=False,
        seed=0,
        verdict="smooth",
        standard_error=None,
    ):
        """Success probability for a Gaussian error density (physical units), with the
        bracket the representation allows (`probability_conservative`,
        `probability_optimistic`).

        With `standard_error` (e.g. 0.001) the daemon integrates directionally from 4096
        directions (or `samples`, if given smaller) and adds directions until the estimate is
        that precise, in one round trip; the answer's `samples` is the count it used."""
        if standard_error is not None:
            if not (np.isfinite(standard_error) and standard_error > 0):
                raise ValueError(
                    f"a standard error must be a positive number (got {standard_error})"
                )
            samples, directional = min(samples, 4096), True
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
            verdict=wire.verdict_code(verdict),
            seed=seed,
            samples=samples,
            standard_error=standard_error or 0.0,
        )
        for i in range(k):
            request.mean[i] = mean[i]
        for i, v in enumerate(cov.ravel()):
            request.covariance[i] = v
        return self._ask_probability(request)

    def success_probability_mixture(
        self, weights, means, covariances, samples=1 << 16, seed=0, verdict="smooth"
    ):
        """Success probability for a Gaussian mixture (a pose estimator's multi-modal
        estimate): `weights` (n values, not negative, not all 0), `means` (n, K) and
        `covariances` (n, K, K), physical units, at most `wire.MIXTURE_CAPACITY` components,
        each integrated by quasi-Monte Carlo with its weight's share of `samples` points."""
        w = np.asarray(weights, dtype=np.float64).ravel()
        m = np.atleast_2d(np.asarray(means, dtype=np.float64))
        n, k = m.shape
        c = np.asarray(covariances, dtype=np.float64).reshape(-1, k, k) if m.size else None
        if not 1 <= n <= wire.MIXTURE_CAPACITY or w.size != n or c is None or c.shape[0] != n:
            raise ValueError(
                f"a mixture needs 1 to {wire.MIXTURE_CAPACITY} components, each with a weight, "
                f"a mean of K values and a K x K covariance (got {w.size} weights, means "
                f"{m.shape}, covariances {None if c is None else c.shape})"
            )
        request = wire.ProbabilityRequest(
            layout_version=wire.LAYOUT_VERSION,
            dims=k,
            density=wire.DENSITY["mixture"],
            estimator=wire.ESTIMATOR["qmc"],
            verdict=wire.verdict_code(verdict),
            seed=seed,
            samples=samples,
            components=n,
        )
        for i in range(n):
            request.weights[i] = w[i]
            for j in range(k):
                request.means[i * wire.MAX_DIMS + j] = m[i, j]
            for j, v in enumerate(c[i].ravel()):
                request.covariances[i * wire.MAX_DIMS * wire.MAX_DIMS + j] = v
        return self._ask_probability(request)

    def _ask_probability(self, request):
        """Sends a ProbabilityRequest and returns its answer (waiting at least 10 s)."""
        send = self._send_copy(
            "probability",
            wire.ProbabilityRequest,
            wire.ProbabilityResponse,
            request,
            self._probability_bell,
        )
        t = max(self.timeout_s, 10.0)
        return self._probability_result(self._request(send, t, resend_after_s=t).payload().contents)

    @staticmethod
    def _probability_result(r):
        check_status(r.header)
        return Probability(
            probability=r.probability,
            standard_error=r.standard_error,
            probability_conservative=r.probability_conservative,
            probability_optimistic=r.probability_optimistic,
            mass_beyond=r.mass_beyond,
            samples=r.samples,
            generation=r.header.generation,
            instance=r.header.instance,
        )
