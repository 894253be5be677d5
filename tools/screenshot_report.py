"""A screenshot of a run's report.html in headless Chromium, at a given frame: the README's
picture (``make results``). Needs Debian's chromium and chromium-driver and selenium (the dev
extra). Usage: python tools/screenshot_report.py RUN_DIR OUT.png [FRAME_INDEX]"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parents[1]))
from tests.viewers import browser, open_report


def main(run_dir: str, out: str, frame: int = 0) -> None:
    driver = browser()
    try:
        open_report(driver, Path(run_dir) / "report.html")
        driver.execute_script("window.twistcap.setFrame(arguments[0])", frame)
        error = driver.execute_script("return window.twistcap.error")
        if error:
            raise SystemExit(f"{run_dir}/report.html: {error}")
        driver.save_screenshot(out)
    finally:
        driver.quit()
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *(int(a) for a in sys.argv[3:4]))
