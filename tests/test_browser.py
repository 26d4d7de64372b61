"""notebooks/07_explorer.ipynb in a real browser. JupyterLab serves a copy of the notebook
(its out_dir and cache_dir set to a temporary folder), headless Chromium driven by
Playwright opens it and runs all its cells (Run > Run All Cells), then moves the zeta slider
one step with the keyboard. The notebook's one figure must be replaced by a new drawing
whose title has the new value: the title is read from the displayed PNG itself (the
explorer writes the figure's title into the PNG's "Title" text when it renders it), so the
check is on the image the browser shows, not on a label drawn beside it.

Needs playwright (environment.txt) and the system's Chromium (Debian: apt-get install
chromium; .ci/run installs it): $GEARDYN_CHROMIUM if set, else `chromium` on PATH, else
/usr/bin/chromium. Playwright's own browser download is not used. Without them the test
is skipped, unless GEARDYN_REQUIRE_BROWSER=1 (set by .ci/run), where it fails."""
import base64
import io
import json
import os
import re
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import nbformat
import psutil
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = "07_explorer.ipynb"
# Chromium on a closed network: no first-run, sync, component or background fetches (they
# stall on refused connections), no QUIC, no GPU, no sandbox (CI runs as root)
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--no-proxy-server"]
SERVER_START_S = 90         # JupyterLab up
FIRST_DRAWING_S = 150       # kernel start, numba kernels from their cache, the first HBM + NS
REDRAW_S = 150              # a new zeta: a new HBM response and NS motion
NO_LOCAL_PROXY = urllib.request.build_opener(urllib.request.ProxyHandler({}))


def _missing(why):
    if os.environ.get("GEARDYN_REQUIRE_BROWSER") == "1":
        pytest.fail(f"GEARDYN_REQUIRE_BROWSER=1, but {why}")
    pytest.skip(why)


@pytest.fixture
def chromium():
    """The system's Chromium (checked before JupyterLab is started)."""
    env = os.environ.get("GEARDYN_CHROMIUM")
    if env:
        if not (Path(env).is_file() and os.access(env, os.X_OK)):
            _missing(f"GEARDYN_CHROMIUM={env} is not an executable file")
        return env
    found = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").is_file() else None)
    if not found:
        _missing("no Chromium: neither `chromium` on PATH nor /usr/bin/chromium "
                 "(Debian: apt-get install chromium)")
    return found


@pytest.fixture
def sync_playwright():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("playwright is not installed (pip install playwright; it is in environment.txt)")
    return sync_playwright


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _notebook_copy(tmp_path):
    """The notebook with its outputs sent to tmp_path (a cell after the parameters cell, as
    papermill injects one), in a folder of its own that JupyterLab serves."""
    nb = nbformat.read(ROOT / "notebooks" / NOTEBOOK, as_version=4)
    [i] = [i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", [])]
    nb.cells.insert(i + 1, nbformat.v4.new_code_cell(
        f"out_dir = {str(tmp_path / 'out')!r}\ncache_dir = {str(tmp_path / 'cache')!r}",
        metadata={"tags": ["injected-parameters"]}))
    root = tmp_path / "notebooks"
    root.mkdir()
    nbformat.write(nb, root / NOTEBOOK)
    return root


def _stop(proc):
    """Stop the server and everything it started (kernels run in sessions of their own, so
    the process tree, not the process group): SIGTERM, then SIGKILL what is left."""
    try:
        tree = [psutil.Process(proc.pid)]
        tree += tree[0].children(recursive=True)
    except psutil.NoSuchProcess:
        tree = []
    for p in tree:
        try:
            p.terminate()
        except psutil.NoSuchProcess:
            pass
    _, alive = psutil.wait_procs(tree, timeout=15)
    for p in alive:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(alive, timeout=5)
    proc.wait(timeout=5)


@pytest.fixture
def lab(tmp_path):
    """A JupyterLab server on a free port serving the notebook's copy; yields (url, token).
    Its configuration, data, settings, workspaces and runtime files (and the kernel's IPython
    directory) live in tmp_path too: no user's set-up comes in, nothing is written to ~."""
    root = _notebook_copy(tmp_path)
    token, port = secrets.token_hex(16), _free_port()
    env = dict(os.environ, JUPYTER_CONFIG_DIR=str(tmp_path / "jupyter_config"),
               JUPYTER_DATA_DIR=str(tmp_path / "jupyter_data"),
               JUPYTER_RUNTIME_DIR=str(tmp_path / "jupyter_runtime"), IPYTHONDIR=str(tmp_path / "ipython"))
    cmd = [sys.executable, "-m", "jupyterlab", "--no-browser", "--allow-root", "--ServerApp.ip=127.0.0.1",
           f"--port={port}", "--ServerApp.port_retries=0", f"--IdentityProvider.token={token}",
           f"--ServerApp.root_dir={root}",
           f"--LabServerApp.user_settings_dir={tmp_path / 'lab_settings'}",
           f"--LabServerApp.workspaces_dir={tmp_path / 'lab_workspaces'}",
           "--LabApp.news_url=None", "--LabApp.extension_manager=readonly",
           "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"]
    # no "official Jupyter news?" toast over the notebook
    notification = (tmp_path / "lab_settings" / "@jupyterlab" / "apputils-extension"
                    / "notification.jupyterlab-settings")
    notification.parent.mkdir(parents=True)
    notification.write_text(json.dumps({"fetchNews": "false"}))
    with open(tmp_path / "jupyterlab.log", "w") as log:       # the server keeps its own copy
        proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + SERVER_START_S
        while True:
            if proc.poll() is not None:
                pytest.fail(f"JupyterLab exited ({proc.returncode}):\n"
                            + (tmp_path / "jupyterlab.log").read_text()[-3000:])
            try:
                with NO_LOCAL_PROXY.open(f"{url}/api/status?token={token}", timeout=5) as r:
                    json.load(r)
                break
            except OSError:
                if time.monotonic() > deadline:
                    pytest.fail(f"JupyterLab not up after {SERVER_START_S} s:\n"
                                + (tmp_path / "jupyterlab.log").read_text()[-3000:])
                time.sleep(0.5)
        yield url, token
    finally:
        _stop(proc)


def _png_title(src):
    """The "Title" text of a PNG shown as a data URL."""
    assert src and src.startswith("data:image/png;base64,"), (src or "")[:60]
    return Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1]))).text.get("Title", "")


def _until(page, what, done, timeout_s, status=None):
    """Poll done() until it holds; fail at once on a traceback in the notebook or a "not
    drawn" summary (their text in the message), or after timeout_s."""
    errors = page.locator('.jp-NotebookPanel .jp-OutputArea-output[data-mime-type="application/vnd.jupyter.stderr"]'
                          ).filter(has_text="Traceback")
    deadline = time.monotonic() + timeout_s
    while not done():
        if errors.count():
            pytest.fail(f"{what}: an error in the notebook:\n{errors.first.inner_text()[-3000:]}")
        if status is not None and status.count() and status.inner_text().startswith("not drawn"):
            pytest.fail(f"{what}: {status.inner_text()}")
        if time.monotonic() > deadline:
            pytest.fail(f"{what}: not within {timeout_s} s")
        page.wait_for_timeout(500)


def test_explorer_redraws_in_a_browser(chromium, sync_playwright, lab, tmp_path):
    url, token = lab
    t0 = time.monotonic()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
        page = None
        try:
            page = browser.new_page(viewport={"width": 1500, "height": 1100})
            page.goto(f"{url}/lab/tree/{NOTEBOOK}?token={token}", timeout=SERVER_START_S * 1000)
            # the notebook open, its kernel up and idle (the status bar says so)
            page.locator(".jp-StatusBar-TextItem", has_text=re.compile(r"^Python 3.*\| Idle$")).wait_for(
                timeout=SERVER_START_S * 1000)
            # Run > Run All Cells (enabled: the notebook has its kernel)
            page.locator(".lm-MenuBar-item", has_text=re.compile(r"^Run$")).click()
            page.locator(".lm-Menu .lm-Menu-item:not(.lm-mod-disabled)").filter(
                has=page.get_by_text("Run All Cells", exact=True)).click()
            outputs = page.locator(".jp-NotebookPanel .jp-OutputArea-output")
            status = outputs.filter(has_text=re.compile(r"^(drawn|drawing|not drawn)"))
            figure = page.locator(".jp-NotebookPanel .jp-OutputArea-output img")
            _until(page, "the first drawing", lambda: status.count() and status.inner_text().startswith("drawn:"),
                   FIRST_DRAWING_S, status)
            # one figure in the whole notebook, titled with the start values
            assert figure.count() == 1
            first = figure.get_attribute("src")
            assert _png_title(first).startswith("Case IV, zeta = 0.013, k_C4 = 1838, "), _png_title(first)
            # the zeta slider (its widgets rendered), one step up (0.001) with the keyboard
            # on its handle, as a user would
            zeta = page.locator(".widget-hslider").filter(
                has=page.locator(".widget-label", has_text=re.compile(r"^zeta$")))
            zeta.locator(".widget-readout", has_text=re.compile(r"^0\.013$")).wait_for(timeout=30_000)
            zeta.locator(".noUi-handle").focus()
            page.keyboard.press("ArrowRight")
            zeta.locator(".widget-readout", has_text=re.compile(r"^0\.014$")).wait_for(timeout=10_000)
            # the kernel takes the change: the figure is replaced (still the only one) by a
            # drawing whose own title has zeta = 0.014, the summary under it a new one
            _until(page, "the redraw after zeta 0.013 -> 0.014",
                   lambda: figure.count() == 1 and figure.get_attribute("src") != first
                   and status.inner_text().startswith("drawn:"), REDRAW_S, status)
            assert figure.count() == 1 and status.count() == 1
            title = _png_title(figure.get_attribute("src"))
            assert title.startswith("Case IV, zeta = 0.014, k_C4 = 1838, I_f = 0.138, "), title
            assert "'completed': True" in status.inner_text() and "'cache': 'computed'" in status.inner_text()
        except BaseException:
            if page is not None:
                page.screenshot(path=str(tmp_path / "failure.png"))
                print(f"screenshot: {tmp_path / 'failure.png'}; server log: {tmp_path / 'jupyterlab.log'}")
            raise
        finally:
            browser.close()
    print(f"in the browser: {time.monotonic() - t0:.0f} s")
