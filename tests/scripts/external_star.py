"""An "external simulator" for the plan/import test: the star subtask written again in Python.

Reads a latticedb plan (JSON lines) and writes one outcome line per sample, as a laboratory
setup or another simulator would. Usage: external_star.py PLAN OUTCOMES
"""
import json
import math
import sys


def main(plan_path, outcomes_path):
    with open(plan_path) as plan:
        header = json.loads(plan.readline())["plan"]
        params = header["subtask_parameters"]
        r0 = params["base_radius_lattice_units"]
        amplitude = params["amplitude"]
        scales = [a["physical_per_lattice_unit"] for a in header["error_axes"]]
        k = len(scales)
        with open(outcomes_path, "w") as out:
            for line in plan:
                sample = json.loads(line)
                s = [x / c for x, c in zip(sample["e_x"], scales)]
                r = math.sqrt(sum(v * v for v in s))
                inside = True
                if r > 0:
                    u = [v / r for v in s]
                    f = 0.0
                    for i in range(0, k - 1, 2):
                        f += u[i] * u[i] * u[i] - 3.0 * u[i] * u[i + 1] * u[i + 1]
                    if k % 2 == 1:
                        f += u[-1] * u[-1] * u[-1]
                    inside = r <= r0 * (1 + amplitude * f)
                e_y = [scales[i] * (math.sin(s[i]) + 0.25 * s[(i + 1) % k] * s[(i + 1) % k]) for i in range(k)]
                out.write(json.dumps({"id": sample["id"], "success": inside, "e_y": e_y}) + "\n")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
