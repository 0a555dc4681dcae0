"""The one headless Chromium the dashboard's test and its cost benchmark drive."""

from __future__ import annotations

import os
import shutil
import tempfile
import weakref
from typing import Any

from jointctl_ros.ros.processes import scratch_root

CHROMIUM = os.environ.get("JOINTCTL_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("JOINTCTL_CHROMEDRIVER", "/usr/bin/chromedriver")


def headless_chromium(window: tuple[int, int], logs: bool = False) -> Any:
    """A selenium Chrome driver on a headless Chromium of ``window`` pixels; ``logs``
    keeps the browser console and the network log for the caller to read.

    Debian's ``chromium`` and ``chromium-driver`` (paths overridable by environment), WebGL
    in software (SwiftShader, which headless Chromium only enables when told it is
    acceptable), and no host but this machine: every other name fails to resolve, and the
    background services that would phone out are off.
    """
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-dev-shm-usage",
        "--use-gl=swiftshader",
        "--enable-unsafe-swiftshader",
        f"--window-size={window[0]},{window[1]}",
        "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-default-apps",
    ):
        options.add_argument(arg)
    if logs:
        options.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    # Chromium leaves its singleton-socket folders in $TMPDIR: give it one of its own,
    # removed once the driver is gone (after quit(), at the latest at exit).
    scratch = tempfile.mkdtemp(prefix="jointctl-chromium-", dir=scratch_root())
    service = Service(CHROMEDRIVER, env={**os.environ, "TMPDIR": scratch})
    try:
        driver = webdriver.Chrome(options=options, service=service)
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    weakref.finalize(driver, shutil.rmtree, scratch, ignore_errors=True)
    # A loaded 2-core machine renders WebGL in software slowly: generous limits.
    driver.set_page_load_timeout(120)
    driver.set_script_timeout(120)
    return driver
