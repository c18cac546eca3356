"""What the benchmarks share: the machine a benchmark ran on and writing its section of
docs/performance.md.

Shared by the scripts in benchmarks/ (run as ``python benchmarks/<script>.py``: this folder
is then on sys.path).
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import re
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Sequence


def load_average() -> str:
    """1-minute load average (other processes on the machine slow every row)."""
    try:
        return f"{os.getloadavg()[0]:.2f}"
    except OSError:
        return "unknown"


def package_version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def cpu_name() -> str:
    """The CPU model (lscpu's "Model name"), else what platform knows."""
    cpu = platform.processor() or platform.machine()
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return cpu
    found = re.search(r"^Model name:\s*(.+)$", lscpu, re.MULTILINE)
    return found.group(1).strip() if found else cpu


def machine_info(packages: Sequence[str]) -> dict[str, str]:
    """CPU, logical CPUs, OS, Python, the versions of ``packages``, today and the load."""
    return {"cpu": cpu_name(), "logical_cpus": str(os.cpu_count()),
            "os": f"{platform.system()} {platform.release()}",
            "python": platform.python_version(),
            **{name: package_version(name) for name in packages},
            "date": _dt.date.today().isoformat(), "load_average": load_average()}


def update_doc(path: Path, section: str, heading: str) -> None:
    """Replace the section under ``heading`` of ``path`` (up to the next ``## `` heading), or
    append it; other sections are kept as they are."""
    text = path.read_text() if path.exists() else "# Performance\n"
    pattern = re.compile(rf"^{re.escape(heading)}\n.*?(?=^## |\Z)", re.MULTILINE | re.DOTALL)
    if pattern.search(text):
        text = pattern.sub(lambda _: section.rstrip() + "\n\n", text, count=1).rstrip() + "\n"
    else:
        text = text.rstrip() + "\n\n" + section.rstrip() + "\n"
    path.write_text(text)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]], text_columns: int) -> str:
    """A Markdown table; the columns after the first ``text_columns`` are right-aligned."""
    lines = ["| " + " | ".join(header) + " |",
             "| " + " | ".join("---" if i < text_columns else "---:"
                               for i in range(len(header))) + " |"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)
