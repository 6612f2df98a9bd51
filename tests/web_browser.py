"""Debian's headless Chromium driven through chromedriver (selenium), for the web monitor's
browser test and its screenshots in docs/: ``python -m tests.web_browser URL PNG`` writes one.
Started with the flags this machine's closed network needs (no background networking)."""

from __future__ import annotations

import os
import shutil
import sys
import tempfile

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


def available() -> bool:
    if not (os.path.exists(CHROMIUM) and os.path.exists(CHROMEDRIVER)):
        return False
    try:
        import selenium  # noqa: F401
    except ImportError:
        return False
    return True


def browser(width: int = 1280, height: int = 1500):
    """A headless Chromium (selenium WebDriver); quit() it when done."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    profile = tempfile.mkdtemp(prefix="fieldplc-chromium-")
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic",
              "--no-first-run", "--disable-background-networking", "--disable-component-update",
              "--disable-sync", "--disable-dev-shm-usage", f"--user-data-dir={profile}",
              f"--window-size={width},{height}"):
        opts.add_argument(a)
    try:
        drv = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    except BaseException:
        shutil.rmtree(profile, ignore_errors=True)
        raise
    quit_browser = drv.quit

    def quit_and_remove_profile():
        try:
            quit_browser()
        finally:
            shutil.rmtree(profile, ignore_errors=True)

    drv.quit = quit_and_remove_profile
    return drv


def screenshot(url: str, path: str, wait_s: float = 6.0) -> None:
    import time
    b = browser()
    try:
        b.get(url)
        time.sleep(wait_s)
        b.save_screenshot(path)
    finally:
        b.quit()


if __name__ == "__main__":
    screenshot(sys.argv[1], sys.argv[2])
