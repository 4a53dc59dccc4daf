"""Render a Meshcat recording (``Meshcat.StaticHtml()``) in headless Chromium and check the hand shows.

    python benchmarks/render_recording.py recording.html --out shot.png

Renders the page three times at the end of its animation: as saved, with the hand and taxels
hidden, and with only the taxels hidden. Pixels that differ between the first and the second
are the hand's (the grid and desk alone make any screenshot "non-blank"); between the first and
the third, the taxels'. Prints JSON; exits 1 when the hand covers fewer than ``--min-pixels``.
Needs ``/usr/bin/chromium`` (Debian: ``apt-get install -y chromium``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

from plant.hand_model import MODEL_NAME
from plant.meshcat_skin import TAXEL_PREFIX

CHROMIUM = "/usr/bin/chromium"
HAND_PATH = f"/drake/visualizer/{MODEL_NAME}"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-gl=angle",
         "--use-angle=swiftshader", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--no-first-run", "--hide-scrollbars"]
# Hides scene paths again and again, so the order of the page's own (async) commands is moot.
_HIDE = """<script>
setInterval(function() {{ for (const p of {paths}) {{
  viewer.set_property(p.split("/").filter(s => s.length > 0), "visible", false); }} }}, 50);
</script>
</body>"""


def _chromium(cmd, timeout: float):
    """Run chromium in its own process group; on timeout kill that group. Returns (rc, stderr)."""
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout)
        return proc.returncode, err
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return None, "timed out"


def render(html: Path, png: Path, chromium: str = CHROMIUM, size=(800, 600), budget_ms: int = 8000,
           timeout: float = 30.0, attempts: int = 3) -> tuple:
    """Screenshot ``html`` after ``budget_ms`` of virtual time (the animation has played to its
    end); returns (RGB array, chromium runs). Chromium now and then stalls in virtual time on a page of
    several hundred ``fetch(data:)`` commands: each try gets ``timeout`` seconds, and the last
    falls back to a real-time ``--timeout``."""
    err = ""
    for attempt in range(attempts):
        png.unlink(missing_ok=True)
        wait = f"--virtual-time-budget={budget_ms}" if attempt < attempts - 1 else f"--timeout={budget_ms}"
        with tempfile.TemporaryDirectory() as profile:
            cmd = [chromium, *FLAGS, f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
                   wait, f"--screenshot={png}", html.resolve().as_uri()]
            rc, err = _chromium(cmd, timeout)
        if rc == 0 and png.exists():
            return np.asarray(Image.open(png).convert("RGB")).astype(np.int16), attempt + 1
    raise RuntimeError(f"chromium gave no screenshot of {html} in {attempts} tries: {err[-2000:]}")



def with_hidden(html: Path, paths, out: Path) -> Path:
    """A copy of ``html`` that hides the given scene paths."""
    text = html.read_text(encoding="utf-8")
    if "</body>" not in text:
        raise ValueError(f"{html}: no </body>; not a Meshcat StaticHtml page")
    head, _, tail = text.rpartition("</body>")
    out.write_text(head + _HIDE.format(paths=json.dumps(list(paths))) + tail, encoding="utf-8")
    return out


def changed(a: np.ndarray, b: np.ndarray, threshold: int = 30) -> np.ndarray:
    """Mask of pixels whose largest channel difference exceeds ``threshold`` (0..255)."""
    return np.abs(a - b).max(axis=2) > threshold


def check(html: Path, out: Path, chromium: str = CHROMIUM, hand_path: str = HAND_PATH,
          taxel_path: str = TAXEL_PREFIX, min_pixels: int = 500, size=(800, 600)) -> dict:
    """Render and compare; the returned dict is what the script prints."""
    start = time.perf_counter()
    full, runs = render(html, out, chromium, size)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        bare, n = render(with_hidden(html, [hand_path, taxel_path], tmp / "bare.html"), tmp / "bare.png",
                         chromium, size)
        no_taxels, m = render(with_hidden(html, [taxel_path], tmp / "no_taxels.html"), tmp / "no_taxels.png",
                              chromium, size)
    hand = changed(full, bare)
    taxels = changed(full, no_taxels)
    r, b = full[..., 0], full[..., 2]
    warm = taxels & (r > 150) & (b < 110)  # yellow to red: taxels under load
    return {
        "file": str(html), "out": str(out), "nonblank": bool(hand.sum() >= min_pixels),
        "hand_pixels": int(hand.sum()), "taxel_pixels": int(taxels.sum()),
        "loaded_taxel_pixels": int(warm.sum()), "width": int(full.shape[1]), "height": int(full.shape[0]),
        "min_pixels": min_pixels, "render_s": round(time.perf_counter() - start, 2), "chromium_runs": runs + n + m,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("html", type=Path, help="a page written by Meshcat.StaticHtml()")
    parser.add_argument("--out", type=Path, default=Path("shot.png"), help="screenshot (PNG) to write")
    parser.add_argument("--chromium", default=CHROMIUM)
    parser.add_argument("--hand-path", default=HAND_PATH)
    parser.add_argument("--taxel-path", default=TAXEL_PREFIX)
    parser.add_argument("--min-pixels", type=int, default=500, help="hand pixels below this: blank")
    parser.add_argument("--size", default="800x600", help="window WIDTHxHEIGHT")
    args = parser.parse_args(argv)
    if shutil.which(args.chromium) is None:
        print(json.dumps({"error": f"{args.chromium} not found; apt-get install -y chromium"}))
        return 2
    if not args.html.is_file():
        print(json.dumps({"error": f"{args.html}: no such file"}))
        return 2
    size = tuple(int(v) for v in args.size.lower().split("x"))
    result = check(args.html, args.out, args.chromium, args.hand_path, args.taxel_path, args.min_pixels, size)
    print(json.dumps(result))
    return 0 if result["nonblank"] else 1


if __name__ == "__main__":
    sys.exit(main())
