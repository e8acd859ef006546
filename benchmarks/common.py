"""What every benchmark records: the machine, the commit, the settings; JSON + Markdown."""

from __future__ import annotations

import contextlib
import json
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def git_commit() -> str:
    """The HEAD commit, with '-dirty' when tracked files differ from it (other than the results
    under benchmarks/results/, which one benchmark writes before the next runs)."""
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            [
                "git",
                "status",
                "--porcelain",
                "--untracked-files=no",
                "--",
                ".",
                ":!benchmarks/results",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
        ).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def machine_info() -> dict[str, Any]:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gb = None
    with contextlib.suppress(ValueError, OSError):
        mem_gb = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory_gib": mem_gb,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "load_avg_1m_5m_15m": [round(x, 2) for x in os.getloadavg()],
    }


def cpu_jiffies() -> tuple[int, int]:
    """(steal, total) jiffies of all CPUs from /proc/stat ((0, 0) where there is none): steal is
    the time the hypervisor gave this VM's CPUs to others, which no process here is charged."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def steal_fraction(before: tuple[int, int], after: tuple[int, int]) -> float | None:
    """The part of the machine's CPU time between two ``cpu_jiffies()`` that was stolen."""
    total = after[1] - before[1]
    return (after[0] - before[0]) / total if total > 0 else None


def percent(x: float | None) -> str:
    """A fraction as a percentage for the Markdown ("-" when unknown)."""
    return "-" if x is None else f"{100 * x:.1f}%"


def percentiles(values, ps=(50, 90, 95, 99)) -> dict[str, float]:
    """{"p50": ..., ...} of a list of numbers (empty -> NaN)."""
    a = np.asarray(list(values), dtype=float)
    if a.size == 0:
        return {f"p{p}": float("nan") for p in ps}
    return {f"p{p}": float(np.percentile(a, p)) for p in ps}


def write_results(name: str, data: dict[str, Any], markdown: str, out_dir: Path = RESULTS) -> Path:
    """Write ``<name>.json`` (with commit, machine and time added) and ``<name>.md``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    record = {
        "benchmark": name,
        "commit": git_commit(),
        "machine": machine_info(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **data,
    }
    path = out_dir / f"{name}.json"
    path.write_text(json.dumps(record, indent=2, sort_keys=False, default=float) + "\n")
    header = (
        f"# {name} benchmark\n\ncommit `{record['commit']}` on {record['machine']['cpu']} "
        f"({record['machine']['cores']} cores), {record['date']}\n\n"
    )
    (out_dir / f"{name}.md").write_text(header + markdown.rstrip() + "\n")
    return path


def md_table(rows: list[dict[str, Any]], columns: list[str]) -> str:
    """A Markdown table of ``rows`` with the given column keys."""

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)
