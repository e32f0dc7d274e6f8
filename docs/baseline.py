#!/usr/bin/env python3
"""A kernel-classifier baseline for docs/validation.md: an RBF support vector machine trained on
random simulations drawn from the validation's error density, scored on the same held-out
perturbations as the lattice's verdicts.

    python3 docs/baseline.py TRAIN_REPORT TEST_REPORT [--train N] [--json]

Both reports are `latticedb validate --out DIR` reports (DIR/report.json): TRAIN_REPORT's
perturbations, simulated for real, are the training set (give `validate` another --seed and
--perturbations at least the database's simulation count: the SVM then gets as many
simulations as the lattice did); TEST_REPORT holds the held-out perturbations and the lattice's
verdicts. --train N uses the first N training perturbations (a prefix of a draw is a draw).

Features are the errors divided by the density's standard deviations; C and gamma are chosen by
3-fold cross-validation (accuracy) on at most 4000 training points over a small grid, then the
SVM is fitted on the whole training set. Needs numpy and scikit-learn.
"""

import argparse
import json
import sys
import time

import numpy as np
from sklearn.model_selection import GridSearchCV
from sklearn.svm import SVC

VERDICTS = ["cautious", "boundary", "conservative", "interpolated", "optimistic", "smooth"]


def load(path):
    with open(path) as f:
        report = json.load(f)
    errors = np.array([p["error"] for p in report["perturbations"]], dtype=float)
    success = np.array([p["success"] for p in report["perturbations"]], dtype=bool)
    return report, errors, success


def rates(predicted, actual):
    tp = np.sum(predicted & actual)
    fp = np.sum(predicted & ~actual)
    tn = np.sum(~predicted & ~actual)
    fn = np.sum(~predicted & actual)
    return {
        "successes_found": tp / max(tp + fn, 1),
        "false_positive_rate_among_failures": fp / max(fp + tn, 1),
        "accuracy": (tp + tn) / max(len(actual), 1),
        "probability": float(np.mean(predicted)),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("train")
    parser.add_argument("test")
    parser.add_argument("--train-size", type=int, default=None, dest="n")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    train_report, x_train, y_train = load(args.train)
    test_report, x_test, y_test = load(args.test)
    if args.n is not None:
        if args.n > len(y_train):
            sys.exit(f"--train-size {args.n}: the training report has {len(y_train)}")
        x_train, y_train = x_train[: args.n], y_train[: args.n]
    sigma = np.array(test_report["summary"]["sigma"], dtype=float)
    if sigma.shape != (x_test.shape[1],) or not np.allclose(
        train_report["summary"]["sigma"], sigma
    ):
        sys.exit("the training and test reports must share one error density (sigma)")
    scale = lambda x: x / sigma
    started = time.time()
    search_n = min(4000, len(y_train))
    grid = GridSearchCV(
        SVC(kernel="rbf"),
        {"C": [1.0, 10.0, 100.0], "gamma": [0.1, 0.3, 1.0]},
        cv=3,
        n_jobs=-1,
    )
    grid.fit(scale(x_train[:search_n]), y_train[:search_n])
    svm = SVC(kernel="rbf", **grid.best_params_)
    svm.fit(scale(x_train), y_train)
    predicted = svm.predict(scale(x_test)).astype(bool)
    seconds = time.time() - started
    rows = {"svm": rates(predicted, y_test)}
    for verdict in VERDICTS:
        got = np.array(
            [p[f"predicted_{verdict}"] for p in test_report["perturbations"]], dtype=bool
        )
        rows[verdict] = rates(got, y_test)
    result = {
        "database": test_report["summary"]["name"],
        "test_perturbations": int(len(y_test)),
        "true_probability": float(np.mean(y_test)),
        "training_simulations": int(len(y_train)),
        "svm_parameters": grid.best_params_,
        "svm_seconds": seconds,
        "rows": rows,
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(
        f"{result['database']}: {len(y_test)} held-out perturbations "
        f"({100 * result['true_probability']:.1f} % successes); SVM on {len(y_train)} "
        f"simulations, {grid.best_params_}, {seconds:.0f} s"
    )
    for name, r in rows.items():
        print(
            f"  {name:<13} found {100 * r['successes_found']:6.2f} %  "
            f"FP among failures {100 * r['false_positive_rate_among_failures']:5.2f} %  "
            f"correct {100 * r['accuracy']:6.2f} %"
        )


if __name__ == "__main__":
    main()
