"""Redraw docs/figures/report.png, the README's figure, from a reproduction's report.

    tendency reproduce --preset paper --seed 0 --jobs 2 --out runs/paper
    python scripts/report_screenshot.py runs/paper/report.html            # -> docs/figures/report.png

The page is rendered by a headless Chromium (``chromium``, ``chromium-browser`` or ``google-chrome`` on the
PATH, or ``--browser``) at a laptop-sized window; its top is the paper's table with ours beside it.
"""
from __future__ import annotations

import argparse
import pathlib
import shutil
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
BROWSERS = ("chromium", "chromium-browser", "google-chrome")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", type=pathlib.Path, help="a reproduction's report.html")
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "docs" / "figures" / "report.png")
    ap.add_argument("--size", default="1280,900", help="window width,height in pixels (default: %(default)s)")
    ap.add_argument("--browser", default=None, help="the browser binary (default: the first of "
                                                    f"{', '.join(BROWSERS)} on the PATH)")
    args = ap.parse_args(argv)
    if not args.report.is_file():
        print(f"report_screenshot: no report at '{args.report}'", file=sys.stderr)
        return 2
    browser = args.browser or next((b for b in map(shutil.which, BROWSERS) if b), None)
    if browser is None:
        print(f"report_screenshot: no browser found ({', '.join(BROWSERS)}); pass --browser", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="report-screenshot-") as profile:
        shot = pathlib.Path(profile) / "report.png"
        done = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                               f"--user-data-dir={profile}", f"--window-size={args.size}", f"--screenshot={shot}",
                               args.report.resolve().as_uri()], capture_output=True, text=True, timeout=120)
        if done.returncode != 0 or not shot.is_file():
            print(f"report_screenshot: the browser failed ({done.stderr.strip().splitlines()[-1:]})", file=sys.stderr)
            return 1
        args.out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, args.out)
    print(f"{args.out}: {args.report} at {args.size}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
