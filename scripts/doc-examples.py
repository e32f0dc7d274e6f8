#!/usr/bin/env python3
"""Runs every shell example of the documentation, so that a stale example fails CI.

    python3 scripts/doc-examples.py [--list] [--keep] [DOCUMENT ...]

The documents are README.md, docs/*.md, bench/README.md and clients/c/README.md (or only the
ones named). The rules, which the documents follow:

- Only blocks fenced ```sh are run, in document order. Blocks fenced otherwise are not run:
  ```text for output, ```console for commands that cannot run in a test (Slurm submission,
  kubectl, `cargo bench`, long benchmark runs, anything that needs a cargo build), ```cpp and
  the like for code, and a bare ``` fence neither.
- Each document runs in a scratch directory of its own (a fresh temporary directory, removed
  afterwards unless --keep) that holds symlinks to the repository's data/, scripts/, clients/
  and docs/, so that the documents' relative paths work. Whatever an example writes belongs in
  the scratch directory: a file created, changed or removed in the repository's data/,
  scripts/, docs/ or clients/ (outside src/, include/, build and cache folders) during a
  document is an error of that document.
- In a block, backslash-continued lines are joined into one command; blank lines and comment
  lines are skipped; a trailing `# comment` is fine. Each command runs by itself in
  `bash -o pipefail -c COMMAND`, in the scratch directory, with standard input empty: `cd`,
  variables and `export` do not carry over to the next command.
- `cargo run --release -- ARGS` runs `latticedb ARGS` and `cargo run --release -p
  latticedb-bench -- ARGS` runs `latticedb-bench ARGS`. The commands' PATH starts with a
  directory holding `latticedb` (a link to $LATTICEDB_BIN, default target/debug/latticedb of
  the repository, or of $CARGO_TARGET_DIR when set) and `latticedb-bench` (a link to
  $LATTICEDB_BENCH_BIN, default the latticedb-bench beside $LATTICEDB_BIN), then the virtual
  environment target/pyvenv/bin, so that `latticedb`, `python3` and `pip` are those, in the
  commands and in what they start (`--simulator 'python3 ...'`). clients/python/test.sh makes
  that environment and runs before this script. No other cargo command may appear in an sh
  block.
- A leading `apt-get install ... &&` is dropped (CI installs the system packages: .ci/run). The
  test command (`cargo test ...`, `bash clients/python/test.sh`, `python3
  scripts/doc-examples.py`, alone or joined by `&&`) is not run again.
- `latticedb serve ...` (the daemon runs in the foreground; a trailing `&` is allowed) is
  started in the background, and the script waits up to 60 s for "ready" on its standard error;
  a daemon that exits or never says it fails the document. At the end of the document it is
  stopped with SIGTERM and must exit 0 within 10 s. Daemons serve database names (file
  stems): the documents run one after the other, so a document's daemons are gone before the
  next document starts its own. (A second daemon of a name already served refuses at once,
  naming the first one's pid, so a leftover daemon fails the document.)
- Every other command must exit 0 within 120 s. The first command that fails ends its
  document (the rest of it depends on what failed) and is printed with the document, the line
  number and its output; the other documents still run.

At the end it prints a summary (documents, commands run, blocks skipped by fence, total time)
and exits with status 1 if anything failed. Standard library only.
"""

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LINKED = ("data", "scripts", "clients", "docs")
# Trees under the linked folders that others write while this runs (builds, the refactoring of
# sources): not watched for writes.
UNWATCHED = {"src", "include", "build", "target", "__pycache__", ".pytest_cache"}
COMMAND_TIMEOUT_S = 120
READY_TIMEOUT_S = 60
STOP_TIMEOUT_S = 10
OUTPUT_TAIL = 60  # lines of a failed command's output printed

FENCE = re.compile(r"^(\s*)(`{3,}|~{3,})\s*([^\s`]*)")
APT_GET = re.compile(r"^(sudo\s+)?apt-get\s+install\b[^&;|]*&&\s*")
TEST_COMMAND = re.compile(
    r"^(cargo\s+test\b|bash\s+clients/python/test\.sh\b|python3\s+scripts/doc-examples\.py\b)"
)
CARGO_RUN_BENCH = re.compile(r"\bcargo\s+run\s+--release\s+-p\s+latticedb-bench\s+--(?=\s|$)")
CARGO_RUN = re.compile(r"\bcargo\s+run\s+--release\s+--(?=\s|$)")
OTHER_CARGO = re.compile(r"(^|[;&|(`]\s*|\$\(\s*)cargo\s")
SERVE = re.compile(r"^latticedb\s+serve\b")
BACKGROUND = re.compile(r"\s&\s*(#[^'\"]*)?$")
READY = re.compile(r"\bready\b")


class Failure(Exception):
    """A document's example that did not do what the document says."""


def default_documents():
    docs = [ROOT / "README.md"]
    docs += sorted((ROOT / "docs").glob("*.md"))
    docs += [ROOT / "bench" / "README.md", ROOT / "clients" / "c" / "README.md"]
    return docs


def fenced_blocks(path):
    """Every fenced block of a Markdown file: (language, [(line number, text)])."""
    lines = path.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        match = FENCE.match(lines[i])
        if not match:
            i += 1
            continue
        indent, fence, language = match.groups()
        body = []
        i += 1
        while i < len(lines):
            stripped = lines[i].strip()
            if stripped.startswith(fence) and set(stripped) == {fence[0]}:
                break
            text = lines[i]
            body.append((i + 1, text[len(indent):] if text.startswith(indent) else text.lstrip()))
            i += 1
        i += 1
        yield language, body


def commands(body):
    """The commands of a block: (line number, command), continued lines joined."""
    parts, first = [], None
    for number, text in body:
        if not parts:
            stripped = text.strip()
            if not stripped or stripped.startswith("#"):
                continue
            first = number
        text = text.rstrip()
        if text.endswith("\\"):
            parts.append(text[:-1].strip())
            continue
        parts.append(text.strip())
        yield first, " ".join(parts)
        parts = []
    if parts:
        yield first, " ".join(parts)


def translate(command):
    """('test', command) for the test command, else ('serve' | 'run', the command to run)."""
    command = APT_GET.sub("", command.strip(), count=1)
    if all(TEST_COMMAND.match(part.strip()) for part in command.split("&&")):
        return "test", command
    command = CARGO_RUN_BENCH.sub("latticedb-bench", command)
    command = CARGO_RUN.sub("latticedb", command)
    if OTHER_CARGO.search(command):
        raise Failure(
            "only `cargo run --release [-p latticedb-bench] -- ARGS` can run here: fence a "
            "block with another cargo command ```console"
        )
    if SERVE.match(command):
        return "serve", BACKGROUND.sub("", command)
    if BACKGROUND.search(command):
        raise Failure("only `serve` may run in the background (a trailing &)")
    return "run", command


def tree_state():
    """Size and modification time of every watched file under the linked folders."""
    state = {}
    for name in LINKED:
        for folder, subfolders, files in os.walk(ROOT / name):
            subfolders[:] = [
                s for s in subfolders if s not in UNWATCHED and not s.endswith(".egg-info")
            ]
            for file in files:
                path = os.path.join(folder, file)
                try:
                    st = os.lstat(path)
                except FileNotFoundError:
                    continue
                state[os.path.relpath(path, ROOT)] = (st.st_size, st.st_mtime_ns)
    return state


def plural(n, word):
    return f"{n} {word}" + ("" if n == 1 else "s")


def tail(text, lines=OUTPUT_TAIL):
    rows = text.rstrip("\n").splitlines()
    if len(rows) > lines:
        rows = [f"... ({len(rows) - lines} lines before)"] + rows[-lines:]
    return "\n".join("    " + row for row in rows)


def run_command(command, cwd, env):
    """Runs one command: (exit status or None on timeout, output, seconds)."""
    start = time.monotonic()
    process = subprocess.Popen(
        ["bash", "-o", "pipefail", "-c", command],
        cwd=cwd,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        output, _ = process.communicate(timeout=COMMAND_TIMEOUT_S)
        status = process.returncode
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        output, _ = process.communicate()
        status = None
    return status, output.decode("utf-8", "replace"), time.monotonic() - start


class Daemon:
    """A `latticedb serve` started in the background, its standard error collected."""

    def __init__(self, command, cwd, env):
        self.command = command
        self.lines = []
        self.ready = threading.Event()
        self.process = subprocess.Popen(
            ["bash", "-c", "exec " + command],
            cwd=cwd,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        for raw in self.process.stderr:
            line = raw.decode("utf-8", "replace").rstrip("\n")
            self.lines.append(line)
            if READY.search(line):
                self.ready.set()

    def output(self):
        return "\n".join(self.lines)

    def wait_ready(self):
        deadline = time.monotonic() + READY_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.ready.wait(0.1):
                return
            if self.process.poll() is not None:
                self.reader.join(1)
                raise Failure(
                    f"the daemon exited with status {self.process.returncode} before it was "
                    f"ready (another daemon serving the same names?)"
                )
        raise Failure(f"the daemon did not say it was ready within {READY_TIMEOUT_S} s")

    def stop(self):
        """SIGTERM; the daemon's exit status (None if it had to be killed)."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait()
                self.reader.join(1)
                return None
        self.reader.join(1)
        return self.process.returncode


def environment(bin_dir):
    """The commands' environment: our latticedb and the virtual environment first on PATH."""
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    if not target.is_absolute():
        target = ROOT / target
    binary = Path(os.environ.get("LATTICEDB_BIN", target / "debug" / "latticedb"))
    if not binary.is_absolute():
        binary = ROOT / binary
    bench = Path(os.environ.get("LATTICEDB_BENCH_BIN", binary.parent / "latticedb-bench"))
    if not bench.is_absolute():
        bench = ROOT / bench
    venv = ROOT / "target" / "pyvenv"
    problems = []
    if not os.access(binary, os.X_OK):
        problems.append(f"no latticedb binary at {binary} (build it, or set LATTICEDB_BIN)")
    if not os.access(bench, os.X_OK):
        problems.append(f"no latticedb-bench at {bench} (set LATTICEDB_BENCH_BIN)")
    if not os.access(venv / "bin" / "python3", os.X_OK):
        problems.append(
            f"no virtual environment at {venv}: run `bash clients/python/test.sh` first, or "
            f"`python3 -m venv target/pyvenv && target/pyvenv/bin/pip install "
            f"'./clients/python[test]'`"
        )
    if problems:
        raise SystemExit("doc-examples: " + "; ".join(problems))
    os.symlink(binary, bin_dir / "latticedb")
    os.symlink(bench, bin_dir / "latticedb-bench")
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(bin_dir), str(venv / "bin"), env.get("PATH", "")])
    env["VIRTUAL_ENV"] = str(venv)
    env.pop("PYTHONHOME", None)
    env["LATTICEDB_BIN"] = str(binary)
    env["LATTICEDB_BENCH_BIN"] = str(bench)
    return env, binary, bench


class Stats:
    def __init__(self):
        self.documents = 0
        self.commands = 0
        self.daemons = 0
        self.test_commands = 0
        self.skipped = {}
        self.failures = []


def run_document(path, env, stats, keep, listing):
    name = os.path.relpath(path, ROOT)
    stats.documents += 1
    work = []
    for language, body in fenced_blocks(path):
        if language != "sh":
            key = language or "(bare)"
            stats.skipped[key] = stats.skipped.get(key, 0) + 1
            continue
        work.extend(commands(body))
    if not work:
        return
    if listing:
        for line, command in work:
            try:
                kind, translated = translate(command)
            except Failure as error:
                kind, translated = "ERROR", f"{command}  ({error})"
            print(f"{name}:{line}: [{kind}] {translated}")
        return
    scratch = Path(tempfile.mkdtemp(prefix="latticedb-doc-"))
    for folder in LINKED:
        os.symlink(ROOT / folder, scratch / folder)
    print(f"== {name} (in {scratch})", flush=True)
    before = tree_state()
    daemons = []
    line, command, output = None, None, ""
    try:
        for line, command in work:
            output = ""
            kind, command = translate(command)
            if kind == "test":
                stats.test_commands += 1
                print(f"   {name}:{line}  (the test command, not run again)", flush=True)
                continue
            if kind == "serve":
                start = time.monotonic()
                daemon = Daemon(command, scratch, env)
                daemons.append(daemon)
                try:
                    daemon.wait_ready()
                finally:
                    output = daemon.output()
                stats.daemons += 1
                print(
                    f"   {name}:{line}  {time.monotonic() - start:6.1f} s  {command}  "
                    f"(in the background)",
                    flush=True,
                )
                continue
            status, output, seconds = run_command(command, scratch, env)
            stats.commands += 1
            print(f"   {name}:{line}  {seconds:6.1f} s  {command}", flush=True)
            if status is None:
                raise Failure(f"did not finish within {COMMAND_TIMEOUT_S} s")
            if status != 0:
                raise Failure(f"exited with status {status} after {seconds:.1f} s")
        line, command, output = None, None, ""
        for daemon in daemons:
            status = daemon.stop()
            if status != 0:
                line, command, output = None, daemon.command, daemon.output()
                raise Failure(
                    "the daemon did not stop within "
                    f"{STOP_TIMEOUT_S} s of SIGTERM"
                    if status is None
                    else f"the daemon exited with status {status} on SIGTERM"
                )
        after = tree_state()
        changed = sorted(p for p in set(before) | set(after) if before.get(p) != after.get(p))
        if changed:
            line, command, output = None, None, "\n".join(changed)
            raise Failure("wrote into the repository (through the scratch directory's links)")
    except Failure as error:
        where = f"{name} line {line}" if line is not None else name
        message = f"FAILED {where}: {error}"
        if command is not None:
            message += f"\n  $ {command}"
        if output.strip():
            message += "\n" + tail(output)
        for daemon in daemons:
            if daemon.process.poll() is None:
                daemon.stop()
            if daemon.lines and daemon.command != command:
                message += f"\n  daemon `{daemon.command}`:\n" + tail(daemon.output(), 20)
        print(message, flush=True)
        stats.failures.append(message)
    finally:
        for daemon in daemons:
            if daemon.process.poll() is None:
                daemon.stop()
        if keep:
            print(f"   kept {scratch}")
        else:
            shutil.rmtree(scratch, ignore_errors=True)


def main():
    parser = argparse.ArgumentParser(
        description="Run every ```sh example of the documentation (rules: this script's "
        "docstring)."
    )
    parser.add_argument("documents", nargs="*", help="only these Markdown files")
    parser.add_argument("--list", action="store_true", help="print the commands, run nothing")
    parser.add_argument("--keep", action="store_true", help="keep the scratch directories")
    args = parser.parse_args()
    documents = [Path(d).resolve() for d in args.documents] or default_documents()
    start = time.monotonic()
    stats = Stats()
    bin_dir = Path(tempfile.mkdtemp(prefix="latticedb-doc-bin-"))
    try:
        env = None
        if not args.list:
            env, binary, bench = environment(bin_dir)
            print(f"doc-examples: latticedb = {binary}, latticedb-bench = {bench}", flush=True)
        for path in documents:
            run_document(path, env, stats, args.keep, args.list)
    finally:
        shutil.rmtree(bin_dir, ignore_errors=True)
    skipped = ", ".join(f"{k} {v}" for k, v in sorted(stats.skipped.items())) or "none"
    print(
        f"doc-examples: {plural(stats.documents, 'document')}, "
        f"{plural(stats.commands, 'command')} run, {plural(stats.daemons, 'daemon')} served, "
        f"{plural(stats.test_commands, 'test command')} not run again; blocks not run, by "
        f"fence: {skipped}; {time.monotonic() - start:.0f} s; {len(stats.failures)} failed"
    )
    if stats.failures:
        print("\n\n".join(stats.failures), file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
