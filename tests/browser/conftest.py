"""The workbook in JupyterLab, driven by a real browser (Debian's chromium + chromedriver through Selenium).

One JupyterLab server for the whole suite: a free localhost port, a random token, the repository's .venv
kernel, quick mode, and a temporary notebook folder and results folder (``WORKBOOK_RESULTS``), so no committed
file is written. The server is stopped at the end; when a test fails its log is printed with the failure and kept
in pytest's temporary folder. Without chromium and chromedriver (``.ci/run`` installs them) the tests skip.
"""

from __future__ import annotations

import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from helpers.core.config import REPO_ROOT

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
WINDOW = (1280, 1000)
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-dev-shm-usage", "--enable-unsafe-swiftshader", "--use-gl=angle", "--use-angle=swiftshader",
                  "--force-device-scale-factor=1", "--hide-scrollbars"]
#: ``WORKBOOK_UPDATE_FIGURES=1`` copies the suite's screenshots to docs/figures (the README shows them).
FIGURES = REPO_ROOT / "docs" / "figures"


def _missing() -> str | None:
    if CHROMIUM is None or CHROMEDRIVER is None:
        return "chromium and chromium-driver are absent (apt-get install chromium chromium-driver; .ci/run does)"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "the selenium package is absent (pip install -e '.[dev]')"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Lab:
    """A running JupyterLab server: ``url(path)`` opens a file of ``root``; ``log`` is its output."""

    def __init__(self, root: Path, results: Path, log: Path, port: int, token: str, proc):
        self.root, self.results, self.log, self.port, self.token, self.proc = root, results, log, port, token, proc

    def url(self, path: str = "") -> str:
        return f"http://127.0.0.1:{self.port}/lab{'/tree/' + path if path else ''}?token={self.token}"

    def log_tail(self, n: int = 60) -> str:
        lines = self.log.read_text(errors="replace").splitlines() if self.log.is_file() else []
        return "\n".join(lines[-n:])


def pytest_runtest_makereport(item, call):
    """A failing browser test carries the JupyterLab log's tail and where the whole log is kept."""
    lab = getattr(item.session, "_workbook_lab", None)
    if call.excinfo is not None and lab is not None:
        item.add_report_section(call.when, "jupyterlab log", f"(kept at {lab.log})\n{lab.log_tail()}")
        item.session._workbook_lab_failed = True


@pytest.fixture(scope="session")
def lab(request, tmp_path_factory):
    reason = _missing()
    if reason:
        pytest.skip(reason)
    base = tmp_path_factory.mktemp("lab")
    root, results, settings = base / "notebooks", base / "results", base / "settings"
    for p in (root, results, settings / "@jupyterlab" / "apputils-extension"):
        p.mkdir(parents=True)
    # no news or update checks (the network is closed), no workspace saved outside the temporary folder
    (settings / "@jupyterlab" / "apputils-extension" / "notification.jupyterlab-settings").write_text(
        '{"fetchNews": "false", "checkForUpdates": false}')
    port, token = _free_port(), secrets.token_hex(16)
    env = dict(os.environ, WORKBOOK_QUICK="1", WORKBOOK_RESULTS=str(results), JUPYTERLAB_SETTINGS_DIR=str(settings),
               JUPYTERLAB_WORKSPACES_DIR=str(base / "workspaces"), JUPYTER_RUNTIME_DIR=str(base / "runtime"))
    env.pop("MPLBACKEND", None)  # the kernel starts like a student's: inline, until `%matplotlib widget`
    log = base / "jupyterlab.log"
    cmd = [sys.executable, "-m", "jupyter", "lab", "--no-browser", "--ip=127.0.0.1", f"--port={port}",
           "--port-retries=0", f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={root}",
           "--LabApp.expose_app_in_browser=True", "--ServerApp.open_browser=False", "--LabApp.news_url=None",
           "--LabApp.extension_manager=readonly", *(["--allow-root"] if os.geteuid() == 0 else [])]
    with open(log, "w") as fh:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=root)
    server = Lab(root, results, log, port, token, proc)
    request.session._workbook_lab = server
    try:
        deadline = time.time() + 60
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/api/status?token={token}", timeout=2).read()
                break
            except OSError as e:
                if proc.poll() is not None or time.time() > deadline:
                    raise RuntimeError(f"JupyterLab did not start ({e}); log {log}:\n{server.log_tail()}") from e
                time.sleep(0.3)
        yield server
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if not getattr(request.session, "_workbook_lab_failed", False):
            shutil.rmtree(base / "runtime", ignore_errors=True)


@pytest.fixture(scope="session")
def browser(lab, tmp_path_factory):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in CHROMIUM_FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    opts.add_argument(f"--window-size={WINDOW[0]},{WINDOW[1]}")
    driver = webdriver.Chrome(options=opts, service=Service(CHROMEDRIVER))
    driver.set_script_timeout(120)
    try:
        yield driver
    finally:
        driver.quit()


@pytest.fixture(scope="session")
def screenshots(tmp_path_factory):
    """Where the suite's screenshots go; with WORKBOOK_UPDATE_FIGURES=1 they are copied to docs/figures."""
    out = tmp_path_factory.mktemp("screenshots")
    yield out
    if os.environ.get("WORKBOOK_UPDATE_FIGURES", "0") == "1":
        for p in sorted(out.glob("*.png")):
            shutil.copyfile(p, FIGURES / p.name)
