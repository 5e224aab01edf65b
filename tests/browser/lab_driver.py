"""Driving JupyterLab from Selenium: open a notebook, run it, ask its kernel, click, screenshot.

JupyterLab runs with ``expose_app_in_browser``, so ``window.jupyterapp`` gives the command registry (open, run
all) and the notebook's kernel connection (to read the figure's transform the way a student's cell would).
"""

from __future__ import annotations

import json
import time
import uuid
from pathlib import Path

import numpy as np

from helpers.core import io
from helpers.core.config import REPO_ROOT

NOTEBOOKS = REPO_ROOT / "notebooks"


def notebook_copy(name: str, dest: Path, upto: str, replace: dict[str, str] | None = None,
                  extra: list[str] | None = None, as_name: str | None = None) -> Path:
    """Copy notebook ``name`` to ``dest`` (as ``as_name``) with its cells up to the first code cell containing ``upto``.

    ``replace`` maps old -> new text in that last cell (each old text must be there); ``extra`` are code cells
    appended after it. Outputs are stripped; the committed notebook is not touched.
    """
    nb = json.loads((NOTEBOOKS / name).read_text(encoding="utf-8"))
    idx = [i for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code" and upto in "".join(c["source"])]
    if not idx:
        raise AssertionError(f"{name} has no code cell containing {upto!r}")
    cells = nb["cells"][: idx[0] + 1]
    src = "".join(cells[-1]["source"])
    for old, new in (replace or {}).items():
        if old not in src:
            raise AssertionError(f"{name}: the cell with {upto!r} no longer contains {old!r}")
        src = src.replace(old, new)
    cells[-1]["source"] = src
    for code in extra or []:
        cells.append({"cell_type": "code", "execution_count": None, "id": uuid.uuid4().hex[:8], "metadata": {},
                      "outputs": [], "source": code})
    for c in cells:
        if c["cell_type"] == "code":
            c["outputs"], c["execution_count"] = [], None
    nb["cells"] = cells
    out = dest / (as_name or name)
    out.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    return out


def wait_for(driver, script: str, timeout: float, what: str, *args, poll: float = 0.25):
    """Poll a JavaScript expression (``return ...``) until it is truthy; returns its value."""
    deadline = time.time() + timeout
    while True:
        value = driver.execute_script(script, *args)
        if value:
            return value
        if time.time() > deadline:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(poll)


_PANEL = "const p = window.__panels && window.__panels[arguments[0]];"


def open_notebook(driver, lab, name: str, timeout: float = 60):
    """Open ``name`` (a file in the server's root) in JupyterLab and wait for its kernel to be idle."""
    if not driver.current_url.startswith(f"http://127.0.0.1:{lab.port}/lab"):
        driver.get(lab.url())
        wait_for(driver, "return window.jupyterapp && window.jupyterapp.started !== undefined "
                 "&& document.querySelector('.jp-LabShell')", timeout, "JupyterLab to load")
        wait_for(driver, "return window.jupyterapp.commands.hasCommand('docmanager:open')", timeout,
                 "JupyterLab's commands")
    driver.execute_script(
        "window.__panels = window.__panels || {};"
        "window.jupyterapp.commands.execute('docmanager:open', {path: arguments[0]})"
        ".then(p => { window.__panels[arguments[0]] = p; });", name)
    wait_for(driver, _PANEL + "return p && p.sessionContext.session && p.sessionContext.session.kernel "
             "&& p.sessionContext.session.kernel.connectionStatus === 'connected' "
             "&& p.sessionContext.session.kernel.status === 'idle'", timeout, f"{name}'s kernel", name)
    dialog = driver.execute_script("const d = document.querySelector('.jp-Dialog'); return d && d.innerText;")
    if dialog:  # a dialog would take the keyboard from the notebook
        raise AssertionError(f"JupyterLab shows a dialog: {dialog}")


def run_all(driver, name: str, timeout: float):
    """Run every cell of ``name`` (JupyterLab's Run All) and wait until all ran; a cell's error fails."""
    driver.execute_script(_PANEL + "window.jupyterapp.shell.activateById(p.id);"
                          "window.jupyterapp.commands.execute('notebook:run-all-cells');", name)
    state = (_PANEL + "const cells = p.content.widgets.filter(c => c.model.type === 'code');"
             "for (const c of cells) { for (const o of c.model.outputs.toJSON()) {"
             "  if (o.output_type === 'error') return {error: o.ename + ': ' + o.evalue + '\\n' "
             "  + (o.traceback || []).join('\\n')}; } }"
             "const done = cells.every(c => c.model.executionCount !== null);"
             "return done && p.sessionContext.session.kernel.status === 'idle' ? {done: true} : null;")
    result = wait_for(driver, state, timeout, f"{name} to run", name)
    if "error" in result:
        raise AssertionError(f"{name} failed in JupyterLab:\n{result['error']}")


def kernel(driver, name: str, code: str) -> str:
    """Run ``code`` in ``name``'s kernel (as a cell would, without adding one); returns its stdout."""
    out = driver.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "const p = window.__panels[arguments[0]];"
        "const f = p.sessionContext.session.kernel.requestExecute({code: arguments[1], store_history: false});"
        "let out = '';"
        "f.onIOPub = m => { const t = m.header.msg_type;"
        "  if (t === 'stream') out += m.content.text;"
        "  if (t === 'error') out += '\\nKERNEL ERROR ' + m.content.ename + ': ' + m.content.evalue; };"
        "f.done.then(() => done(out), e => done('\\nKERNEL ERROR ' + e));", name, code)
    if "KERNEL ERROR" in out:
        raise AssertionError(f"kernel code failed: {out}\n--- code:\n{code}")
    return out


def kernel_json(driver, name: str, expr: str):
    """The value of a Python expression in ``name``'s kernel, through JSON."""
    return json.loads(kernel(driver, name, f"import json as _json\nprint(_json.dumps({expr}))").strip())


def screenshot(driver, path: Path, element=None) -> np.ndarray:
    """Save a PNG of the window (or of ``element``) to ``path``; returns it as RGB (H, W, 3)."""
    png = element.screenshot_as_png if element is not None else driver.get_screenshot_as_png()
    path.write_bytes(png)
    return io.read_image(path)[..., :3]
