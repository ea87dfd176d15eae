"""Regenerate docs/performance.md: run the speed and memory benchmarks, one section each.

    .venv/bin/python benchmarks/performance.py [--only NAME[,NAME]] [--list] [--out PATH]
        [--sim SIM] [--options NAME=OPTIONS ...]

Each benchmark runs as a subprocess with the options that give its standard figures (``--list``
prints them, its expected run time and its timeout), one at a time, with a progress line on
stderr. A section holds the commit, date (UTC) and machine it was measured on, the machine's
reference job (``machine.reference_ms``) just before, the exact command and what the script
printed. ``--only`` reruns some benchmarks and keeps the other sections of the existing file;
``--options NAME=OPTIONS`` replaces a benchmark's standard options (its section's command shows
them). The file is rewritten after each benchmark. A failed or timed-out benchmark gets a section
with the tail of its output, the others still run, and the script exits 1 at the end.

bench_simulate keeps its output (``--keep SIM``), and bench_odometry times that folder's survey
(SIM: ``--sim``, else a temporary folder). Where bench_simulate did not write it in this run and
SIM has no survey, ``vcrn simulate --preset paper --every 10`` makes it first (1-2 minutes).

Left out: eval_recognition (an accuracy evaluation; the time per attempt is bench_recognition's
figure), vo_settings (compares odometry settings against the defaults, whose speed is
bench_odometry's), vo_step_errors and screenshot_report (diagnostics without a speed target).
"""

from __future__ import annotations

import argparse
import ast
import os
import re
import shlex
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from machine import describe, reference_ms

ROOT = Path(__file__).resolve().parents[1]
SIM = "{sim}"  # replaced by the simulated folder in a benchmark's options
SIMULATE_TIMEOUT_S = 900
TAIL_LINES = 40
HEADING = re.compile(r"^## (\S+)\s*$")
INTRO = """\
# Performance

Written by `benchmarks/performance.py` (`--only NAME` reruns one section and keeps the others).
Each section is stamped with the commit, the date and the machine, and the time of a fixed
reference job (`machine.reference_ms`: ORB-2000 on a fixed 1200x900 image, single thread) just
before the run. The figures move with the machine and with its load: a shared virtual machine's
speed changes by up to 2-3x within minutes, so a figure is read beside its machine line and its
reference, and two sections taken at different times do not compare. To compare two versions,
time them alternately in one process, as the scripts do (the odometry against its ORB floor, pair
by pair); ratios such as VO / floor move much less than the absolute figures beside them. CPU
time is less affected by other processes' load than wall time."""


@dataclass(frozen=True)
class Benchmark:
    """A script in benchmarks/ and the options that give its standard figures."""

    name: str
    options: tuple[str, ...]
    expected: str
    timeout_s: int

    @property
    def needs_sim(self) -> bool:
        """Whether it reads the simulated folder (rather than writing it)."""
        return self.name != "bench_simulate" and any(SIM in option for option in self.options)


BENCHMARKS = (
    Benchmark("bench_simulate", ("--every", "10", "--keep", SIM), "1-2 min (target < 2 min)", 900),
    Benchmark("bench_odometry", ("--mission", f"{SIM}/survey"), "under 1 min", 600),
    Benchmark("bench_render", ("--repeat", "3"), "1-2 min", 900),
    Benchmark("bench_registration", (), "under 1 min", 600),
    Benchmark("bench_recognition", (), "about 1 min", 600),
    Benchmark("bench_network_store", (), "2-5 min", 1800),
)
BY_NAME = {bench.name: bench for bench in BENCHMARKS}


@dataclass(frozen=True)
class Outcome:
    """A finished command: ``failure`` is None on success, else what went wrong."""

    command: list[str]
    failure: str | None
    stdout: str
    stderr: str
    seconds: float


def shown(command: list[str]) -> str:
    """The command as a shell line, the interpreter relative to the repository where it lies in it."""
    executable = Path(command[0])
    if executable.is_relative_to(ROOT):
        executable = executable.relative_to(ROOT)
    return shlex.join([str(executable), *command[1:]])


def run(command: list[str], timeout_s: int) -> Outcome:
    """Run ``command`` in the repository root in its own process group, killed with its children
    at ``timeout_s``."""
    start = time.perf_counter()
    failure = None
    with subprocess.Popen(
        command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    ) as process:
        try:
            stdout, stderr = process.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            stdout, stderr = process.communicate()
            failure = f"timed out after {timeout_s} s"
        finally:
            if process.poll() is None:  # interrupted: take the benchmark down too
                os.killpg(process.pid, signal.SIGKILL)
    if failure is None and process.returncode != 0:
        failure = f"exit status {process.returncode}"
    return Outcome(command, failure, stdout, stderr, time.perf_counter() - start)


def git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()


def stamp() -> str:
    """Commit, UTC date, machine line and the reference job's median time, as one sentence."""
    commit = f"`{git('rev-parse', '--short', 'HEAD')}`"
    if git("status", "--porcelain", "--untracked-files=no"):
        commit += " + local changes"
    date = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    reference = statistics.median(reference_ms() for _ in range(5))
    return f"Commit {commit}, {date}, {describe()}; reference job {reference:.1f} ms before the run."


def summary(bench: Benchmark) -> str:
    """The first paragraph of the script's docstring, on one line."""
    docstring = ast.get_docstring(ast.parse((ROOT / "benchmarks" / f"{bench.name}.py").read_text())) or ""
    return " ".join(docstring.split("\n\n")[0].split())


def command(bench: Benchmark, options: tuple[str, ...], sim: Path) -> list[str]:
    script = f"benchmarks/{bench.name}.py"
    return [sys.executable, script, *(option.replace(SIM, str(sim)) for option in options)]


def fenced(text: str, language: str = "text") -> str:
    return f"```{language}\n{text.rstrip()}\n```"


def tail(text: str) -> str:
    return "\n".join(text.rstrip().splitlines()[-TAIL_LINES:])


def section(bench: Benchmark, when: str, outcomes: list[Outcome]) -> str:
    """The benchmark's Markdown section: what it measures, the stamp, the commands and the figures
    (or the failure and the tail of the failed command's output)."""
    last = outcomes[-1]
    commands = "\n".join(shown(outcome.command) for outcome in outcomes)
    parts = [
        f"## {bench.name}",
        summary(bench),
        f"{when} Took {sum(o.seconds for o in outcomes):.0f} s.",
        fenced(commands, "sh"),
    ]
    if last.failure is None:
        parts.append(fenced(last.stdout))
    else:
        parts.append(f"**FAILED**: `{shown(last.command)}` {last.failure}. The end of its output:")
        streams = [tail(last.stdout), f"--- stderr ---\n{tail(last.stderr)}" if last.stderr.strip() else ""]
        parts.append(fenced("\n".join(stream for stream in streams if stream)))
    return "\n\n".join(parts)


def read_sections(path: Path) -> dict[str, str]:
    """The sections of an existing performance.md by benchmark name (headings inside fenced
    blocks are not headings)."""
    sections: dict[str, list[str]] = {}
    current, fence = None, False
    for line in path.read_text().splitlines() if path.is_file() else []:
        fence ^= line.startswith("```")
        match = None if fence else HEADING.match(line)
        if match:
            current = match.group(1)
            sections[current] = []
        if current is not None:
            sections[current].append(line)
    return {name: "\n".join(lines).strip() for name, lines in sections.items()}


def write(path: Path, sections: dict[str, str]) -> None:
    """The intro, then the sections: the known benchmarks' in their order, then any others."""
    order = [bench.name for bench in BENCHMARKS if bench.name in sections]
    order += [name for name in sections if name not in BY_NAME]
    path.write_text("\n\n".join([INTRO, *(sections[name] for name in order)]) + "\n")


def parse_options(values: list[str]) -> dict[str, tuple[str, ...]]:
    """``NAME=OPTIONS`` pairs into replaced options by benchmark name."""
    replaced = {}
    for value in values:
        name, sep, options = value.partition("=")
        if not sep or name not in BY_NAME:
            raise SystemExit(
                f"--options {value!r}: expected NAME=OPTIONS with NAME one of {', '.join(BY_NAME)}"
            )
        replaced[name] = tuple(shlex.split(options))
    return replaced


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="comma-separated benchmarks to rerun; the file keeps the others")
    parser.add_argument("--list", action="store_true", help="list the benchmarks and their commands")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "performance.md")
    parser.add_argument(
        "--sim", type=Path, help="simulated folder (bench_simulate writes it; default: temporary)"
    )
    parser.add_argument(
        "--options",
        action="append",
        default=[],
        metavar="NAME=OPTIONS",
        help="replace NAME's standard options ({sim}: the simulated folder)",
    )
    args = parser.parse_args()
    replaced = parse_options(args.options)
    names = args.only.split(",") if args.only else list(BY_NAME)
    unknown = [name for name in names if name not in BY_NAME]
    if unknown:
        parser.error(f"unknown benchmark {', '.join(unknown)}; known: {', '.join(BY_NAME)}")
    chosen = [bench for bench in BENCHMARKS if bench.name in names]
    if args.list:
        for bench in chosen:
            line = shown(command(bench, replaced.get(bench.name, bench.options), Path("SIM")))
            print(f"{bench.name}: {bench.expected}, timeout {bench.timeout_s} s\n    {line}")
        return
    sections = read_sections(args.out)
    failed = []
    with tempfile.TemporaryDirectory(prefix="vcrn-perf-") as tmp:
        sim = (args.sim or Path(tmp) / "SIM").resolve()
        sim_ready = (sim / "survey").is_dir()
        for k, bench in enumerate(chosen, 1):
            progress = f"[{k}/{len(chosen)}] {bench.name}"
            when = stamp()
            outcomes = []
            if bench.needs_sim and not sim_ready:
                print(f"{progress}: simulating {sim} first", file=sys.stderr)
                simulate = [sys.executable, "-m", "vcrn", "simulate", "--preset", "paper", "--out", str(sim)]
                outcomes.append(run([*simulate, "--every", "10", "--overwrite"], SIMULATE_TIMEOUT_S))
                sim_ready = outcomes[-1].failure is None
            if not outcomes or sim_ready:
                line = command(bench, replaced.get(bench.name, bench.options), sim)
                print(
                    f"{progress}: {bench.expected}, timeout {bench.timeout_s} s: {shown(line)}",
                    file=sys.stderr,
                )
                outcomes.append(run(line, bench.timeout_s))
                if bench.name == "bench_simulate":
                    sim_ready = outcomes[-1].failure is None and (sim / "survey").is_dir()
            outcome = outcomes[-1]
            print(f"{progress}: {outcome.failure or 'done'} ({outcome.seconds:.0f} s)", file=sys.stderr)
            if outcome.failure is not None:
                failed.append(bench.name)
            sections[bench.name] = section(bench, when, outcomes)
            write(args.out, sections)
    print(f"wrote {args.out}", file=sys.stderr)
    if failed:
        raise SystemExit(f"failed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
