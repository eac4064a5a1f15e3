"""The one BENCHMARKS.md writer every ``scmp-sim bench ...`` command reports through.

BENCHMARKS.md keeps one section per benchmark between ``<!-- BEGIN name -->`` and
``<!-- END name -->`` markers; a run replaces only its own section (or appends it) and leaves the
rest of the file as it is. A bench builds its section as a list of markdown lines starting with
:func:`section_head` (markers, title, who writes it, the machine) and hands it to
:func:`emit_section`, which prints it and writes it into ``--out`` (unless that is ``-``).

Also here: :func:`machine_info` (what the figures were measured on), :func:`load_average` and
:func:`format_load` (the machine's load at a bench's start and end, since other work skews the
figures), :func:`bench_world` (the world the simulation benchmarks fly: ``portland-gateway-100``,
or ``synthetic-100`` on a bare checkout with no data directory) and :func:`log` (progress lines on
stderr).

Imports: :mod:`scmp_sim.errors`, :mod:`scmp_sim.resources`, :mod:`scmp_sim.world`.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

from scmp_sim.errors import UserError
from scmp_sim.resources import REPO_ROOT
from scmp_sim.world.city import WorldDataError
from scmp_sim.world.scenario import Scenario, load_scenario

#: The world the simulation benchmarks fly by default (needs the Portland data directory) ...
DEFAULT_WORLD = "portland-gateway-100"
#: ... and what they fly instead when no data directory is given (embedded, no files needed).
FALLBACK_WORLD = "synthetic-100"

_HEADER = ("# Benchmarks\n\n"
           "Each section below is written by one `scmp-sim bench ...` command and replaced, between "
           "its `<!-- BEGIN name -->` / `<!-- END name -->` markers, when that command is rerun; "
           "the rest of the file is left as it is.\n\n")


def log(msg: str) -> None:
    """A progress line on stderr (stdout carries the section)."""
    print(msg, file=sys.stderr, flush=True)


def machine_info() -> dict:
    """What the figures were measured on: cpu (model name), cores (logical), usable (cores this
    process may run on), ram (GiB, as text), python, numpy, os, commit (short hash or 'unknown')."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    ram = "unknown"
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    ram = f"{int(line.split()[1]) / 1024 ** 2:.1f} GiB"
                    break
    except (OSError, ValueError, IndexError):
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 1
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, timeout=5, cwd=REPO_ROOT).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "scmp_sim", "planner",
                                "perception"], capture_output=True, text=True, timeout=5, cwd=REPO_ROOT).stdout.strip()
        if commit and dirty:
            commit += " + uncommitted changes to the code"
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return dict(cpu=cpu, cores=os.cpu_count() or 1, usable=usable, ram=ram,
                python=platform.python_version(), numpy=np.__version__,
                os=f"{platform.system()} {platform.release()}", commit=commit or "unknown")


def load_average() -> tuple[float, float, float] | None:
    """The 1, 5 and 15 minute load averages (runnable processes), or None where the platform has
    none (Windows): a bench records them at its start and end, since other work on the machine
    skews its figures."""
    try:
        return os.getloadavg()
    except (AttributeError, OSError):
        return None


def format_load(load) -> str:
    """A :func:`load_average` result as '1.23/0.98/0.75' (1/5/15 min), or 'n/a' for None."""
    return "n/a" if not load else "/".join(f"{x:.2f}" for x in load)


def section_intro(section: str, title: str, command: str, module: str) -> list[str]:
    """The opening lines of a section: the BEGIN marker, the title and who writes it."""
    return [f"<!-- BEGIN {section} -->", f"## {title}", "",
            f"Written by `{command}` ({module}); rerun it to refresh this section.", ""]


def section_head(section: str, title: str, command: str, module: str, extra: str = "") -> list[str]:
    """The first lines of a BENCHMARKS.md section: :func:`section_intro` and a one-line machine
    summary (``extra``, e.g. ``'torch 2.3.0'``, goes after the Python version)."""
    m = machine_info()
    software = f"{m['os']}, Python {m['python']}" + (f", {extra}" if extra else "")
    return section_intro(section, title, command, module) + [
        f"- machine: {m['cpu']}, {m['cores']} cores, {m['ram']} RAM, {software}, "
        f"commit {m['commit']}, {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC"]


def emit_section(out: str, section: str, title: str, lines: list[str], screen: str | None = None) -> None:
    """Print a section (``lines`` from :func:`section_head` on; the END marker is added) and
    write it into the markdown file ``out`` unless that is '-'. ``screen``: print this instead
    of the markdown (a bench with a terminal rendering of its own)."""
    text = "\n".join(lines + [f"<!-- END {section} -->"])
    print(text if screen is None else screen)
    if out != "-":
        write_section(Path(out), section, text)
        print(f"\nwrote the '## {title}' section of {out}")


def write_section(path: Path, section: str, text: str) -> None:
    """Replace the ``section`` block of the markdown file (markers included) or append it; a
    missing file is created with the BENCHMARKS.md header. UserError naming the file when it
    cannot be read or written."""
    path = Path(path)
    begin, end = f"<!-- BEGIN {section} -->", f"<!-- END {section} -->"
    try:
        old = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        old = _HEADER
    except OSError as e:
        raise UserError(f"cannot read {path}: {e.strerror or e}") from None
    text = text.rstrip("\n") + "\n"
    i = old.find(begin)
    j = old.find(end, i + len(begin)) if i >= 0 else -1
    if i >= 0 and j >= 0:
        before = old[:i]
        after = old[j + len(end):].lstrip("\n")
        new = before + text + ("\n" + after if after else "")
    elif old.strip():
        new = old.rstrip("\n") + "\n\n" + text
    else:
        new = _HEADER + text
    try:
        path.write_text(new, encoding="utf-8")
    except OSError as e:
        raise UserError(f"cannot write {path}: {e.strerror or e}") from None


def bench_world(world: str, data_dir: str | None) -> tuple[Scenario, str]:
    """The world a benchmark runs on, and a note for its section: :data:`DEFAULT_WORLD` falls
    back to :data:`FALLBACK_WORLD` when no data directory is given (so the command works on a
    bare checkout). Any other bad world raises its one-line WorldDataError."""
    try:
        return load_scenario(world, data_dir), ""
    except WorldDataError as e:
        if world != DEFAULT_WORLD or "data directory" not in str(e):
            raise
    return (load_scenario(FALLBACK_WORLD),
            f" (the Portland data directory was not given: {FALLBACK_WORLD} instead)")
