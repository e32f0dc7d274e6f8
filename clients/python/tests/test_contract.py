"""A client written from the wire contract alone: every type is built from
`latticedb ipc-layout --json` (nothing is imported from the latticedb package), every service the
contract lists is opened with the types it names, and every code it lists is walked against a
real daemon: each status a request can cause, each density, estimator, verdict and criterion
kind (and the first value past each set, refused with the status the contract says), each
outcome flag, each unit code (a 4D database with axes in metres, radians, newtons and pure
numbers, planned and imported here)."""

import ctypes
import json
import math
import os
import subprocess
import time
from pathlib import Path

import iceoryx2 as iox2
import pytest

ROOT = Path(__file__).resolve().parents[3]
BIN = os.environ.get("LATTICEDB_BIN", str(ROOT / "target" / "debug" / "latticedb"))

CONTRACT = json.loads(
    subprocess.run([BIN, "ipc-layout", "--json"], check=True, capture_output=True).stdout
)
CONST = {c["name"]: c["value"] for c in CONTRACT["constants"]}
DEFAULTS = {c["name"]: c["value"] for c in CONTRACT["daemon_defaults"]}
CODES = {s["name"]: {c["name"]: c["value"] for c in s["codes"]} for s in CONTRACT["codes"]}
SETS = {s["name"]: s for s in CONTRACT["codes"]}
STATUS = CODES["status"]
VERSION = CONTRACT["layout_version"]
PRIMITIVES = {"u8": ctypes.c_uint8, "u32": ctypes.c_uint32, "u64": ctypes.c_uint64, "f64": ctypes.c_double}


def _ctype(spec, types):
    base, _, count = spec.partition("[")
    t = PRIMITIVES.get(base) or types[base]
    return t * int(count.rstrip("]")) if count else t


def _types():
    """ctypes structures of every contract type, checked against its sizes and offsets."""
    types, pending = {}, list(CONTRACT["types"])
    while pending:
        t = pending.pop(0)
        if any(f["type"].split("[")[0] not in PRIMITIVES and f["type"].split("[")[0] not in types for f in t["fields"]):
            pending.append(t)
            continue
        cls = type(
            t["name"],
            (ctypes.Structure,),
            {
                "_fields_": [(f["name"], _ctype(f["type"], types)) for f in t["fields"]],
                "type_name": staticmethod(lambda n=t["type_name"]: n),
            },
        )
        assert ctypes.sizeof(cls) == t["size"] and ctypes.alignment(cls) == t["align"], t["name"]
        for f in t["fields"]:
            assert getattr(cls, f["name"]).offset == f["offset"], (t["name"], f["name"])
        types[t["name"]] = cls
    return types


T = _types()
SERVICES = {s["kind"]: s for s in CONTRACT["services"]}

# The 4D database: one axis per unit code, each with its own scale (physical per lattice unit).
AXES = [("a", "m", "metre", 0.01), ("b", "rad", "radian", 0.1), ("c", "N", "newton", 2.0), ("d", "1", "dimensionless", 1.0)]
SCALES = [a[3] for a in AXES]
RADIUS = 1.3  # the success region: the ball of this radius in lattice units
SUBTASK_BIT = 1 << 8  # a failure reason of the subtask's own, beside the contract's flags


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("contract")
    name = f"pycontract{os.getpid()}"
    plan, outcomes, db = tmp / "plan.jsonl", tmp / "outcomes.jsonl", tmp / f"{name}.ldb"
    axes = ",".join(f"{n}:{u}:{s}" for n, u, _, s in AXES)
    subprocess.run(
        [BIN, "plan", "--dims", "4", "--count", "30", "--epsilon", "0.25", "--max-radius", "2",
         "--axes", axes, "--name", "contract-walk", "--out", str(plan)],
        check=True, capture_output=True,
    )
    lines = []
    with open(plan) as f:
        f.readline()
        for line in f:
            point = json.loads(line)
            u = [x / s for x, s in zip(point["e_x"], SCALES)]
            inside = math.sqrt(sum(v * v for v in u)) <= RADIUS
            flags = CODES["flag"]["success"] if inside else SUBTASK_BIT
            lines.append(json.dumps({"id": point["id"], "flags": flags, "e_y": [u[0] + u[1], u[2] - u[3]]}))
    outcomes.write_text("\n".join(lines) + "\n")
    subprocess.run(
        [BIN, "import", "--plan", str(plan), "--outcomes", str(outcomes), "--out", str(db)],
        check=True, capture_output=True,
    )
    process = subprocess.Popen([BIN, "serve", str(db)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        yield Walker(name), db
    finally:
        process.terminate()
        assert process.wait(timeout=20) == 0


class Walker:
    """Every service of the contract, opened with the types it lists, and the observed statuses."""

    def __init__(self, database):
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        self.node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
        self.ports, self.bells, self.subscribers, self.seen = {}, {}, {}, set()
        deadline = time.monotonic() + 20
        # The readiness rule: `info` is created last, so once it opens every other service
        # opens at the first try.
        for kind in ["info"] + [k for k in SERVICES if k != "info"]:
            s = SERVICES[kind]
            name = iox2.ServiceName.new(s["name"].replace("{database}", database))
            while True:
                try:
                    if s["pattern"] == "event":
                        service = self.node.service_builder(name).event().open()
                        self.bells[kind] = service.notifier_builder().create()
                    elif s["pattern"] == "publish-subscribe":
                        published = s["publishes"]
                        payload = PRIMITIVES[published["type"]]
                        if published["slice"]:
                            payload = iox2.Slice[payload]
                        service = (
                            self.node.service_builder(name)
                            .publish_subscribe(payload)
                            .user_header(PRIMITIVES[published["user_header"]])
                            .open()
                        )
                        self.subscribers[kind] = service.subscriber_builder().create()
                    else:
                        request = T[s["request"]["type"]]
                        response = T[s["response"]["type"]]
                        if s["response"]["slice"]:
                            response = iox2.Slice[response]
                        service = self.node.service_builder(name).request_response(request, response).open()
                        self.ports[kind] = service.client_builder().create()
                    break
                except (iox2.EventOpenError, iox2.RequestResponseOpenError, iox2.PublishSubscribeOpenError):
                    assert kind == "info", f"{kind} missing once info exists"
                    assert time.monotonic() < deadline, f"{kind} never opened"
                    time.sleep(0.05)
        # Ready once info answers.
        self.info()

    def _wait(self, kind, pending):
        self.bells[SERVICES[kind]["doorbell"]].notify()
        deadline = time.monotonic() + 20
        while True:
            response = pending.receive()
            if response is not None:
                return response
            assert time.monotonic() < deadline, f"{kind}: no answer"

    def call(self, kind, request):
        """One request of a single-value response; the response copied out, its status noted."""
        response = self._wait(kind, self.ports[kind].send_copy(request))
        value = type(response.payload().contents).from_buffer_copy(response.payload().contents)
        self.seen.add(value.header.status)
        assert value.header.layout_version == VERSION
        return value

    def batch(self, fill):
        loan = self.ports["batch"].loan_uninit()
        request = T["BatchRequest"].from_address(ctypes.addressof(loan.payload().contents))
        ctypes.memset(ctypes.addressof(request), 0, ctypes.sizeof(request))
        fill(request)
        del request
        response = self._wait("batch", loan.assume_init().send())
        items = response.payload()
        item = T["PredictResponse"]
        # The 0.10 binding's Slice.len() counts bytes; never trust it beyond the capacity.
        n = min(items.len() // ctypes.sizeof(item), SERVICES["batch"]["response"]["max_slice_len"])
        out = [item.from_buffer_copy((ctypes.c_char * ctypes.sizeof(item)).from_address(items.as_ptr() + i * ctypes.sizeof(item))) for i in range(n)]
        for r in out:
            self.seen.add(r.header.status)
        return out

    def info(self, version=VERSION):
        return self.call("info", T["InfoRequest"](layout_version=version, reserved=0))

    def predict(self, error, dims=None, version=VERSION, verdict="cautious"):
        code = CODES["verdict"][verdict] if isinstance(verdict, str) else verdict
        r = T["PredictRequest"](layout_version=version, dims=len(error) if dims is None else dims, verdict=code)
        for i, v in enumerate(error):
            r.error[i] = v
        return self.call("predict", r)


def physical(u):
    return [x * s for x, s in zip(u, SCALES)]


def gaussian(sigma_lattice, samples=1 << 12, estimator="quasi_monte_carlo", verdict="boundary", criterion=None):
    q = T["ProbabilityRequest"](layout_version=VERSION, dims=4, density=CODES["density"]["gaussian"],
                                estimator=CODES["estimator"][estimator], verdict=CODES["verdict"][verdict],
                                seed=3, samples=samples)
    for i, s in enumerate(SCALES):  # K x K, row-major, stride K, physical units squared
        q.covariance[i * 4 + i] = (sigma_lattice * s) ** 2
    if criterion is not None:
        q.criterion = criterion
    return q


def test_info_walks_every_unit_code_and_the_default_verdicts(daemon):
    walker, _ = daemon
    info = walker.info()
    assert info.header.status == STATUS["ok"]
    assert (info.dims, info.output_dims, info.directions) == (4, 2, 30)
    assert bytes(info.subtask).rstrip(b"\0").decode("utf-8") == "contract-walk"
    assert [info.units[i] for i in range(4)] == [CODES["unit"][a[2]] for a in AXES]
    assert sorted(CODES["unit"].values()) == sorted(info.units[i] for i in range(4))
    assert [info.scales[i] for i in range(4)] == SCALES
    assert info.default_verdict in CODES["verdict"].values()
    assert info.default_probability_verdict in CODES["verdict"].values()
    assert walker.info(version=VERSION + 1).header.status == STATUS["bad_layout"]


def test_predict_follows_the_unit_and_unknown_conventions(daemon):
    walker, db = daemon
    inside = walker.predict(physical([0.3, -0.2, 0.1, 0.2]))
    assert inside.header.status == STATUS["ok"] and inside.known == 1 and inside.success == 1
    assert inside.output_dims == 2
    want = json.loads(subprocess.run([BIN, "query", str(db), "--json", "--error",
                                      ",".join(repr(v) for v in physical([0.3, -0.2, 0.1, 0.2]))],
                                     check=True, capture_output=True).stdout)
    assert list(inside.e_y[:2]) == want["e_y"] and inside.cell == want["cell"]
    assert math.isclose(inside.radius_lattice_units, math.sqrt(0.09 + 0.04 + 0.01 + 0.04), rel_tol=1e-12)
    assert walker.predict(physical([0.0, 1.8, 0.0, 0.0])).success == 0
    beyond = walker.predict(physical([3.0, 0.0, 0.0, 0.0]))
    assert beyond.header.status == STATUS["ok"] and beyond.known == 0
    assert (beyond.success, beyond.success_boundary, beyond.success_conservative, beyond.success_optimistic) == (0, 0, 0, 0)
    assert all(math.isnan(v) for v in beyond.e_y) and math.isnan(beyond.success_interpolated)
    assert math.isclose(beyond.radius_lattice_units, 3.0)
    assert walker.predict([0.0] * 3).header.status == STATUS["bad_dimension"]
    assert walker.predict([0.0, math.nan, 0.0, 0.0]).header.status == STATUS["non_finite"]
    assert walker.predict([0.0] * 4, version=VERSION - 1).header.status == STATUS["bad_layout"]


def test_predict_answers_the_verdict_each_request_asks_for(daemon):
    walker, db = daemon
    flag_of = {"boundary": "success_boundary", "conservative": "success_conservative", "optimistic": "success_optimistic"}
    points = [[0.3, -0.2, 0.1, 0.2], [0.0, 1.25, 0.0, 0.0], [0.9, 0.9, 0.0, 0.0], [0.0, 0.0, 1.8, 0.0]]
    for u in points:
        e = physical(u)
        for verdict, code in CODES["verdict"].items():
            r = walker.predict(e, verdict=verdict)
            assert r.header.status == STATUS["ok"] and r.verdict == code, verdict
            if verdict in flag_of:
                assert r.success == getattr(r, flag_of[verdict]), (u, verdict)
            elif verdict == "interpolated":
                assert r.success == int(r.success_interpolated >= 0.5), u
            want = json.loads(subprocess.run([BIN, "query", str(db), "--json", "--verdict", verdict, "--error",
                                              ",".join(repr(v) for v in e)], check=True, capture_output=True).stdout)
            assert want["verdict"] == verdict and bool(r.success) == want["success"], (u, verdict)
    past = max(CODES["verdict"].values()) + 1
    assert walker.predict(physical(points[0]), verdict=past).header.status == STATUS["bad_request"]


def test_instance_names_the_daemon_and_generation_the_file(daemon):
    walker, _ = daemon
    answers = [walker.info(), walker.predict(physical([0.1, 0.0, 0.0, 0.0])), walker.call("probability", gaussian(0.5))]
    instances = {a.header.instance for a in answers}
    assert len(instances) == 1 and 0 not in instances
    assert {a.header.generation for a in answers} == {1}


def test_the_snapshot_is_the_served_file_and_its_header_the_instance(daemon):
    walker, db = daemon
    subscriber = walker.subscribers["snapshot"]
    deadline = time.monotonic() + 20
    while True:
        sample = subscriber.receive()
        if sample is not None:
            break
        assert time.monotonic() < deadline, "no snapshot published"
        time.sleep(0.01)
    payload = sample.payload()
    # The binding's len() of a received slice counts bytes (docs/wire.md); here a byte is an element.
    data = ctypes.string_at(payload.as_ptr(), payload.len())
    assert data == db.read_bytes()
    assert sample.user_header().contents.value == walker.info().header.instance


def test_batch_answers_in_order_and_refuses_a_bad_count_as_a_whole(daemon):
    walker, _ = daemon
    errors = [physical([0.1, 0.0, 0.0, 0.0]), physical([0.0, 0.0, 1.9, 0.0]), physical([0.2, 0.2, 0.2, 0.2])]

    verdicts = [CODES["verdict"]["cautious"]] * 3

    def fill(count, dims=(4, 3, 4)):
        def f(r):
            r.layout_version, r.count = VERSION, count
            for i, (e, k) in enumerate(zip(errors, dims)):
                r.requests[i].layout_version, r.requests[i].dims = VERSION, k
                r.requests[i].verdict = verdicts[i]
                for j, v in enumerate(e):
                    r.requests[i].error[j] = v
        return f

    answers = walker.batch(fill(3))
    assert [a.header.status for a in answers] == [STATUS["ok"], STATUS["bad_dimension"], STATUS["ok"]]
    single = walker.predict(errors[2])
    assert bytes(answers[2]) == bytes(single)
    for count in (0, CONST["BATCH_CAPACITY"] + 1):
        refused = walker.batch(fill(count))
        assert [a.header.status for a in refused] == [STATUS["over_limit"]]
    # A verdict per error: each answered as the single request of that verdict would be.
    verdicts[:] = [CODES["verdict"]["optimistic"], CODES["verdict"]["smooth"], max(CODES["verdict"].values()) + 1]
    answers = walker.batch(fill(3, dims=(4, 4, 4)))
    assert [a.header.status for a in answers] == [STATUS["ok"], STATUS["ok"], STATUS["bad_request"]]
    for a, e, v in zip(answers[:2], errors, verdicts):
        assert bytes(a) == bytes(walker.predict(e, verdict=v))


def test_probability_walks_every_density_estimator_verdict_and_criterion(daemon):
    walker, _ = daemon
    ok = STATUS["ok"]
    by_verdict = {}
    for verdict in CODES["verdict"]:
        r = walker.call("probability", gaussian(0.5, verdict=verdict))
        assert r.header.status == ok, verdict
        assert r.probability_conservative <= r.probability <= r.probability_optimistic, verdict
        by_verdict[verdict] = r.probability
    assert by_verdict["conservative"] == r.probability_conservative
    assert by_verdict["optimistic"] == r.probability_optimistic
    for estimator in CODES["estimator"]:
        r = walker.call("probability", gaussian(0.5, estimator=estimator))
        assert r.header.status == ok and r.estimator == CODES["estimator"][estimator]
        assert 0.5 < r.probability <= 1.0 and r.standard_error >= 0
    box = gaussian(0.5)
    box.density = CODES["density"]["uniform_box"]
    for i, s in enumerate(SCALES):
        box.lower[i], box.upper[i] = -0.5 * s, 0.5 * s
    r = walker.call("probability", box)  # the box lies inside the success ball
    assert r.header.status == ok and r.probability == 1.0
    box.estimator = CODES["estimator"]["directional"]  # Gaussians only
    assert walker.call("probability", box).header.status == STATUS["bad_request"]
    assert set(CODES["density"]) == {"gaussian", "uniform_box", "mixture"}

    # The mixture rule: components from `weights`, `means` and `covariances` (stride K, each
    # component's block at c * MAX_DIMS and c * MAX_DIMS^2), normalised weights, each component
    # with its share of the points. Two halves of the Gaussian at twice the points: its answer.
    def mixture(halves=(0.5, 0.5), samples=1 << 13):
        q = gaussian(0.5, samples=samples)
        q.density = CODES["density"]["mixture"]
        q.components = len(halves)
        for c, w in enumerate(halves):
            q.weights[c] = w
            for i, s in enumerate(SCALES):
                q.covariances[c * CONST["MAX_DIMS"] ** 2 + i * 4 + i] = (0.5 * s) ** 2
        q.covariance[0] = math.nan  # ignored for a mixture
        return q

    single = walker.call("probability", gaussian(0.5))
    r = walker.call("probability", mixture())
    assert r.header.status == ok and r.probability == single.probability
    r = walker.call("probability", mixture(halves=(3.0, 3.0)))  # weights are normalised
    assert r.header.status == ok and r.probability == single.probability
    too_many = mixture(halves=(1.0,) * 2)
    too_many.components = CONST["MIXTURE_CAPACITY"] + 1
    assert walker.call("probability", too_many).header.status == STATUS["over_limit"]
    none = mixture()
    none.components = 0
    assert walker.call("probability", none).header.status == STATUS["over_limit"]
    for halves, status in [((0.5, math.nan), "non_finite"), ((0.5, -0.5), "bad_request"), ((0.0, 0.0), "bad_request")]:
        assert walker.call("probability", mixture(halves=halves)).header.status == STATUS[status], halves
    flat = mixture()
    flat.covariances[0] = 0.0
    assert walker.call("probability", flat).header.status == STATUS["not_positive_definite"]

    def criterion(kind, required=0, forbidden=0, a=(), b=()):
        c = T["Criterion"](kind=CODES["criterion"][kind], required_flags=required, forbidden_flags=forbidden)
        for i, (x, y) in enumerate(zip(a, b)):
            c.a[i], c.b[i] = x, y
        return c

    flag = CODES["flag"]
    recorded = walker.call("probability", gaussian(0.5, criterion=criterion("recorded"))).probability
    same = walker.call("probability", gaussian(0.5, criterion=criterion(
        "flags", flag["success"], flag["simulation_failed"] | flag["unsimulated"]))).probability
    assert same == recorded
    reasons = walker.call("probability", gaussian(0.5, criterion=criterion("flags", SUBTASK_BIT))).probability
    assert 0.0 < reasons < 1.0
    wide = 100.0
    for kind, a, b in [("box", (-wide, -wide), (wide, wide)), ("ellipsoid", (0.0, 0.0), (wide, wide))]:
        r = walker.call("probability", gaussian(0.5, criterion=criterion(kind, flag["success"], 0, a, b)))
        assert r.header.status == ok and r.probability == recorded, kind
    tight = walker.call("probability", gaussian(0.5, criterion=criterion("box", flag["success"], 0, (-0.1, -0.1), (0.1, 0.1))))
    assert tight.probability < recorded

    def refused(edit):
        q = gaussian(0.5)
        edit(q)
        return walker.call("probability", q).header.status

    past = {name: max(CODES[name].values()) + 1 for name in ("density", "estimator", "verdict", "criterion")}
    assert refused(lambda q: setattr(q, "density", past["density"])) == STATUS["bad_request"]
    assert refused(lambda q: setattr(q, "estimator", past["estimator"])) == STATUS["bad_request"]
    assert refused(lambda q: setattr(q, "verdict", past["verdict"])) == STATUS["bad_request"]
    assert refused(lambda q: setattr(q, "criterion", criterion("recorded"))) == ok
    bad_kind = criterion("flags")
    bad_kind.kind = past["criterion"]
    assert refused(lambda q: setattr(q, "criterion", bad_kind)) == STATUS["unknown_criterion"]
    shared_bit = criterion("flags", flag["success"], flag["success"])
    assert refused(lambda q: setattr(q, "criterion", shared_bit)) == STATUS["unknown_criterion"]
    nan_bound = criterion("box", flag["success"], 0, (math.nan, -1.0), (1.0, 1.0))
    crossed = criterion("box", flag["success"], 0, (1.0, -1.0), (-1.0, 1.0))
    flat = criterion("ellipsoid", flag["success"], 0, (0.0, 0.0), (1.0, 0.0))
    for bad in (nan_bound, crossed, flat):
        assert refused(lambda q, c=bad: setattr(q, "criterion", c)) == STATUS["unknown_criterion"]

    def empty_box(q):
        q.density = CODES["density"]["uniform_box"]
        for i, s in enumerate(SCALES):
            q.lower[i], q.upper[i] = -0.5 * s, 0.5 * s
        q.upper[2] = q.lower[2]

    assert refused(empty_box) == STATUS["bad_request"]
    assert refused(lambda q: setattr(q, "samples", 0)) == STATUS["over_limit"]
    assert refused(lambda q: setattr(q, "dims", 3)) == STATUS["bad_dimension"]
    assert refused(lambda q: setattr(q, "layout_version", VERSION + 1)) == STATUS["bad_layout"]

    def nan_mean(q):
        q.mean[0] = math.nan

    assert refused(nan_mean) == STATUS["non_finite"]

    def in_an_8x8_grid(q):  # the convention: stride K, not MAX_DIMS
        for i in range(CONST["MAX_DIMS"] ** 2):
            q.covariance[i] = 0.0
        for i, s in enumerate(SCALES):
            q.covariance[i * CONST["MAX_DIMS"] + i] = (0.5 * s) ** 2

    assert refused(in_an_8x8_grid) == STATUS["not_positive_definite"]

    # The standard-error rule: a positive value grows the count from `samples` until the
    # estimate is that precise, a Gaussian directionally and a box by QMC whatever `estimator`
    # says; NaN is status 2, negative status 6, out of reach status 5. (On this ball every
    # direction's mass is the same: a centred Gaussian's standard error is 0 at once.)
    precise = gaussian(0.5, samples=1 << 12)
    precise.standard_error = 0.002
    r = walker.call("probability", precise)
    assert r.header.status == ok and r.standard_error <= 0.002 and r.samples >= 1 << 12
    assert r.estimator == CODES["estimator"]["directional"]
    box = gaussian(0.5)
    box.density = CODES["density"]["uniform_box"]
    box.estimator = CODES["estimator"]["directional"]
    for i, s in enumerate(SCALES):
        box.lower[i], box.upper[i] = -1.5 * s, 1.5 * s
    box.standard_error = 0.01
    r = walker.call("probability", box)
    assert r.header.status == ok and r.standard_error <= 0.01
    assert r.estimator == CODES["estimator"]["quasi_monte_carlo"]
    assert refused(lambda q: setattr(q, "standard_error", math.nan)) == STATUS["non_finite"]
    assert refused(lambda q: setattr(q, "standard_error", -0.001)) == STATUS["bad_request"]
    # Out of reach: a box straddling the boundary asked to 1e-15, from the most samples.
    box.standard_error, box.samples = 1e-15, DEFAULTS["MAX_SAMPLES"]
    assert walker.call("probability", box).header.status == STATUS["over_limit"]


def test_empirical_chunks_follow_the_contract(daemon):
    walker, _ = daemon

    def chunk(rows, verdict="boundary", dims=4, version=VERSION, samples=None):
        r = T["EmpiricalRequest"](layout_version=version, dims=dims, verdict=CODES["verdict"][verdict],
                                  samples=len(rows) if samples is None else samples)
        for i, v in enumerate(v for row in rows for v in row):
            r.values[i] = v
        return walker.call("probability-empirical", r)

    rows = [physical([0.1, 0.1, 0.0, 0.0]), physical([0.0, 1.9, 0.0, 0.0]), physical([3.0, 0.0, 0.0, 0.0]), physical([0.0, 0.0, 0.2, 0.0])]
    for verdict in CODES["verdict"]:
        r = chunk(rows, verdict)
        assert r.header.status == STATUS["ok"] and r.samples == 4
        assert (r.probability, r.mass_beyond) == (0.5, 0.25), verdict
    assert chunk(rows, samples=0).header.status == STATUS["over_limit"]
    assert chunk(rows, samples=CONST["EMPIRICAL_CAPACITY"] // 4 + 1).header.status == STATUS["over_limit"]
    assert chunk([[math.inf, 0, 0, 0]]).header.status == STATUS["non_finite"]
    assert chunk(rows, dims=3).header.status == STATUS["bad_dimension"]
    assert chunk(rows, version=0).header.status == STATUS["bad_layout"]
    # Chunks combined as the contract says answer what the whole set answers in one request.
    whole = chunk(rows)
    parts = [chunk(rows[:1]), chunk(rows[1:])]
    combined = sum(n * p.probability for n, p in zip((1, 3), parts)) / 4
    assert combined == whole.probability
    assert sum(n * p.mass_beyond for n, p in zip((1, 3), parts)) / 4 == whole.mass_beyond
    r = T["EmpiricalRequest"](layout_version=VERSION, dims=4, verdict=max(CODES["verdict"].values()) + 1, samples=1)
    assert walker.call("probability-empirical", r).header.status == STATUS["bad_request"]


def test_weighted_chunks_follow_the_contract(daemon):
    walker, _ = daemon

    def chunk(rows, weighted=1, samples=None):
        r = T["EmpiricalRequest"](layout_version=VERSION, dims=4, verdict=CODES["verdict"]["boundary"],
                                  samples=len(rows) if samples is None else samples, weighted=weighted)
        for i, v in enumerate(x for row in rows for x in row):
            r.values[i] = v
        return walker.call("probability-empirical", r)

    inside, beyond = physical([0.1, 0.0, 0.0, 0.0]), physical([5.0, 0.0, 0.0, 0.0])
    # Weight 3 inside, 1 beyond D: the weighted fractions.
    r = chunk([inside + [3.0], beyond + [1.0]])
    assert r.header.status == STATUS["ok"] and r.probability == 0.75 and r.mass_beyond == 0.25
    assert chunk([inside + [1.0]], weighted=0, samples=1).header.status == STATUS["ok"]
    assert chunk([inside + [math.nan]]).header.status == STATUS["non_finite"]
    assert chunk([inside + [-1.0]]).header.status == STATUS["bad_request"]
    assert chunk([inside + [0.0]]).header.status == STATUS["bad_request"]
    assert chunk([inside + [1.0]], weighted=2).header.status == STATUS["bad_request"]
    past = CONST["EMPIRICAL_CAPACITY"] // 5 + 1
    assert chunk([inside + [1.0]], samples=past).header.status == STATUS["over_limit"]


def test_every_status_a_request_can_cause_was_seen(daemon):
    """Run last in this module: the statuses the walk above saw are every one the contract lists
    but `internal`, which no request's content causes (a daemon bug)."""
    walker, _ = daemon
    assert walker.seen == set(STATUS.values()) - {STATUS["internal"]}
    assert "never" in SETS["status"]["otherwise"].lower()
