"""Renders a bench report's summary.md as a browser shows it and says whether its plots are on screen.

Usage: report_screenshot.py --report DIR --browser PATH

The markdown becomes HTML (Python-Markdown, tables on) that a headless Chromium screenshots twice: as
written (DIR/summary-with_images.html and .png), and with every image left out, the alt texts kept
(DIR/summary-without_images.html and .png). The plots are what differs between the two: the pixels of
the first that are colour (a line or a shaded window of a plot, not the black, grey and white of text and
tables), against the same count on the copy (link text is the only colour there).

The last line printed is `RESULT {json}`: the screenshots' paths and sizes, the images the page embeds and
how many of them are in DIR, and both colour counts.
"""

import argparse
import json
import pathlib
import re
import subprocess
import sys

import markdown
from PIL import Image

WIDTH_PX = 1280
# Tall enough for the whole report: the figures stack one below the other.
HEIGHT_PX = 16000
# A pixel is colour when its channels spread this much (grey text and table rules spread < 30).
COLOUR_SPREAD = 80


def render(markdown_path: pathlib.Path, html_path: pathlib.Path, with_images: bool) -> None:
    text = markdown_path.read_text(encoding="utf-8")
    if not with_images:
        # ![alt](file) -> alt: the page keeps its words, loses its images.
        text = re.sub(r"!\[([^\]]*)\]\([^)]*\)", r"\1", text)
    body = markdown.markdown(text, extensions=["tables"])
    html_path.write_text(
        "<!doctype html><html><head><meta charset='utf-8'>"
        "<style>body{font-family:sans-serif;max-width:1200px} img{max-width:100%}</style>"
        f"</head><body>{body}</body></html>",
        encoding="utf-8",
    )


def screenshot(browser: str, html_path: pathlib.Path, png_path: pathlib.Path) -> None:
    subprocess.run(
        [
            browser,
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            f"--window-size={WIDTH_PX},{HEIGHT_PX}",
            f"--screenshot={png_path}",
            html_path.resolve().as_uri(),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )


def colour_pixels(png_path: pathlib.Path) -> int:
    image = Image.open(png_path).convert("RGB")
    return sum(
        1 for r, g, b in image.getdata() if max(r, g, b) - min(r, g, b) > COLOUR_SPREAD
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--report", required=True, type=pathlib.Path)
    parser.add_argument("--browser", required=True)
    args = parser.parse_args()
    summary = args.report / "summary.md"
    embedded = re.findall(r"!\[[^\]]*\]\(([^)]*)\)", summary.read_text(encoding="utf-8"))
    result = {
        "embedded": embedded,
        "embedded_present": sum(1 for name in embedded if (args.report / name).is_file()),
    }
    for name, with_images in (("with_images", True), ("without_images", False)):
        html = args.report / f"summary-{name}.html"
        png = args.report / f"summary-{name}.png"
        render(summary, html, with_images)
        screenshot(args.browser, html, png)
        with Image.open(png) as image:
            result[f"{name}_size"] = list(image.size)
        result[f"{name}_png"] = str(png)
        result[f"{name}_colour_pixels"] = colour_pixels(png)
    print("RESULT " + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
