"""Render a vcrn report in headless Chromium and save a screenshot (does the page open, offline?).

Usage: ``python benchmarks/screenshot_report.py REPORT.html --out shot.png [--height 4000]``.
Needs the Debian package ``chromium`` (``apt-get install chromium``). Prints the render time and
the screenshot's size; then look at the PNG.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WIDTH_PX = 1280
TIMEOUT_S = 120


def screenshot(report: Path, out: Path, height: int) -> float:
    """Render ``report`` into ``out`` (PNG) with no network access; returns the seconds it took."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        raise SystemExit("chromium not found: apt-get install chromium")
    with tempfile.TemporaryDirectory(prefix="vcrn-chromium-") as profile:
        start = time.perf_counter()
        subprocess.run(
            [
                browser,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                f"--user-data-dir={profile}",
                "--proxy-server=127.0.0.1:9",  # offline: a self-contained page needs no network
                f"--screenshot={out.resolve()}",
                f"--window-size={WIDTH_PX},{height}",
                report.resolve().as_uri(),
            ],
            check=True,
            capture_output=True,
            timeout=TIMEOUT_S,
        )
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("report", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--height", type=int, default=4000)
    args = parser.parse_args()
    if not args.report.is_file():
        sys.exit(f"{args.report}: report not found")
    seconds = screenshot(args.report, args.out, args.height)
    if not args.out.is_file():
        sys.exit(f"chromium wrote no screenshot to {args.out}")
    print(
        f"rendered {args.report} in {seconds:.1f} s -> {args.out} ({args.out.stat().st_size / 1024:.0f} KiB)"
    )


if __name__ == "__main__":
    main()
