#!/usr/bin/env python3
"""An external simulator for latticedb, as a user of another simulator would write one.

Replace `simulate` with a call into your own simulator (MuJoCo, Isaac Sim, a lab rig); the rest
is the whole protocol (docs/cluster.md). Three ways to run it:

  latticedb refine db.ldb --simulator 'python3 scripts/simulator.py'     # persistent, JSON lines
  python3 scripts/simulator.py --plan plan.jsonl --out outcomes.jsonl    # a plan, for import
  python3 scripts/simulator.py --ask next.jsonl --out outcomes.jsonl     # an ask, for --tell

Add `--shard I/N` to the file modes to compute only the points with id % N == I (job arrays).

The subtask here is an analytic stand-in in any number of dimensions: a rounded box
(superellipsoid, exponent 4) with half-widths of 2-3 cm per axis, shifted off-centre, in metres;
the output error is a smooth nonlinear function of the input error. Standard library only.
"""
import argparse
import json
import math
import sys


def simulate(e_x):
    """One simulated execution: the input error (metres) to (success, output error)."""
    k = len(e_x)
    half_widths = [0.02 + 0.01 * (i % 3) / 2 for i in range(k)]
    centre = [0.002 * ((-1) ** i) for i in range(k)]
    level = sum(((x - c) / a) ** 4 for x, c, a in zip(e_x, centre, half_widths))
    success = level <= 1.0
    e_y = [0.1 * x + 0.5 * x * abs(x) for x in e_x]
    return success, e_y


def in_shard(identifier, shard):
    if shard is None:
        return True
    i, n = (int(v) for v in shard.split("/"))
    return identifier % n == i


def serve(stdin, stdout):
    """The persistent protocol: a hello line, then one request line per point, answered in
    order with one response line each."""
    hello = json.loads(stdin.readline())["hello"]
    if hello["protocol"] != 1:
        raise SystemExit(f"protocol {hello['protocol']} not supported")
    for line in stdin:
        if not line.strip():
            continue
        request = json.loads(line)
        try:
            success, e_y = simulate(request["e_x"])
            response = {"id": request["id"], "success": success, "e_y": e_y}
        except Exception as error:  # report, do not die: latticedb stops with the message
            response = {"id": request["id"], "e_y": [], "error": str(error)}
        stdout.write(json.dumps(response, allow_nan=False) + "\n")
        stdout.flush()


def run_file(path, out, shard):
    """A plan or an ask file: one outcome line per point (plan lines carry ids, ask lines ids
    and the step id, which the outcome must repeat)."""
    lines = []
    with open(path) as f:
        first = json.loads(f.readline())
        for line in f:
            if not line.strip():
                continue
            point = json.loads(line)
            if not in_shard(point["id"], shard):
                continue
            success, e_y = simulate(point["e_x"])
            outcome = {"id": point["id"], "success": success, "e_y": e_y}
            if "ask" in first:
                outcome["step"] = point["step"]
            lines.append(json.dumps(outcome, allow_nan=False))
    with open(out + ".tmp", "w") as f:
        f.write("\n".join(lines) + "\n")
    import os

    os.replace(out + ".tmp", out)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plan", help="a plan file of `latticedb plan`")
    parser.add_argument("--ask", help="an ask file of `latticedb refine --ask`")
    parser.add_argument("--out", help="the outcome file to write")
    parser.add_argument("--shard", help="I/N: only ids with id %% N == I")
    args = parser.parse_args()
    source = args.plan or args.ask
    if source is None:
        serve(sys.stdin, sys.stdout)
    elif args.out is None:
        parser.error("--out is required with --plan or --ask")
    else:
        run_file(source, args.out, args.shard)


if __name__ == "__main__":
    main()
