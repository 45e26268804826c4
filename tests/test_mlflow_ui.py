"""`make ui`'s links: each experiment's runs table, and in a real browser that is what a user sees.

MLflow 3's UI opens a bare ``#/experiments/<id>`` on its GenAI overview ("Send your first trace
to MLflow") in a fresh browser, whatever the experiment's ``mlflow.experimentKind`` tag says;
``pipeline.mlflow_ui`` prints ``#/experiments/<id>/runs`` instead. The browser tests serve a real
store with ``mlflow ui`` on 127.0.0.1 and load the page in headless Chromium (Debian's
/usr/bin/chromium; skipped where it is not installed).
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from html.parser import HTMLParser
from pathlib import Path

import mlflow
import pytest

from pipeline import mlflow_ui

CHROMIUM = Path("/usr/bin/chromium")
EXPERIMENT = "ui-probe-experiment"
RUN_NAME = "ui-probe-run-7f3c"
GENAI_ONBOARDING = "Send your first trace"
BASE_URL = "http://127.0.0.1:5000"


def _quiet_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    env["MLFLOW_DISABLE_TELEMETRY"] = "true"
    return env


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> tuple[str, str, Path]:
    """A sqlite store with one experiment tagged as ``pipeline.runtime.init_mlflow`` tags it,
    holding one finished run: (tracking URI, experiment id, store dir)."""
    root = tmp_path_factory.mktemp("mlflow_store")
    uri = f"sqlite:///{root / 'mlflow.db'}"
    client = mlflow.MlflowClient(tracking_uri=uri)
    experiment_id = client.create_experiment(EXPERIMENT,
                                             artifact_location=(root / "mlartifacts").as_uri())
    client.set_experiment_tag(experiment_id, "mlflow.experimentKind", "custom_model_development")
    run = client.create_run(experiment_id, run_name=RUN_NAME)
    client.log_metric(run.info.run_id, "eval/success_rate", 0.5)
    client.set_terminated(run.info.run_id)
    return uri, experiment_id, root


def _url_of(output: str, name: str) -> str:
    lines = [line for line in output.splitlines() if line.split()[:1] == [name]]
    assert len(lines) == 1, f"no single line for experiment {name!r} in:\n{output}"
    return lines[0].split()[-1]


# ---------------------------------------------------------------------------- the printed links

def test_prints_each_experiments_runs_table_url(store, capsys):
    uri, experiment_id, _ = store
    assert mlflow_ui.main(["--tracking-uri", uri, "--base-url", BASE_URL]) == 0
    out = capsys.readouterr().out
    url = _url_of(out, EXPERIMENT)
    assert url == f"{BASE_URL}/#/experiments/{experiment_id}/runs"
    assert url.endswith(f"/#/experiments/{experiment_id}/runs")
    assert "Default" not in out  # MLflow's empty built-in experiment is not listed


def test_honours_mlflow_tracking_uri(store, capsys, monkeypatch):
    uri, experiment_id, _ = store
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    assert mlflow_ui.tracking_uri() == uri
    assert mlflow_ui.main(["--base-url", "http://localhost:5123/"]) == 0
    url = _url_of(capsys.readouterr().out, EXPERIMENT)
    assert url == f"http://localhost:5123/#/experiments/{experiment_id}/runs"


def test_default_store_is_the_repo_root_database(monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    root = Path(mlflow_ui.__file__).resolve().parent.parent
    assert mlflow_ui.tracking_uri() == f"sqlite:///{root / 'mlflow.db'}"


def test_no_database_says_so_and_creates_none(tmp_path, capsys):
    db = tmp_path / "absent" / "mlflow.db"
    assert mlflow_ui.main(["--tracking-uri", f"sqlite:///{db}"]) == 0
    out = capsys.readouterr().out
    assert "No MLflow database" in out and str(db) in out and "make run" in out
    assert not db.exists() and not db.parent.exists()


def test_store_without_experiments_says_so(tmp_path, capsys):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    mlflow.MlflowClient(tracking_uri=uri).search_experiments()  # creates the tables (+ Default)
    assert mlflow_ui.main(["--tracking-uri", uri]) == 0
    out = capsys.readouterr().out
    assert "No experiments" in out and "make run" in out and "#/experiments" not in out


# ------------------------------------------------------------------------------- in a browser

def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    """The server and whatever it started (its own session): SIGTERM, then SIGKILL."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            pass
        except ProcessLookupError:
            return
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # stragglers of the group, if any
    except ProcessLookupError:
        pass
    proc.wait(timeout=15)


@pytest.fixture(scope="module")
def ui_server(store, tmp_path_factory):
    """``mlflow ui`` as ``make ui`` starts it, on a free port of 127.0.0.1: its base URL."""
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is not installed (Debian: apt-get install chromium); "
                    "the browser checks need it")
    uri, _, root = store
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    log = tmp_path_factory.mktemp("mlflow_ui_log") / "server.log"
    env = _quiet_env()
    env["MLFLOW_SERVER_ENABLE_JOB_EXECUTION"] = "false"  # no job-runner processes for a test
    with open(log, "wb") as log_file:
        proc = subprocess.Popen(
            [str(Path(sys.executable).with_name("mlflow")), "ui", "--host", "127.0.0.1",
             "--port", str(port), "--workers", "1", "--backend-store-uri", uri,
             "--default-artifact-root", str(root / "mlartifacts")],
            stdout=log_file, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while True:
            if proc.poll() is not None:
                pytest.fail(f"mlflow ui exited ({proc.returncode}):\n{log.read_text()[-3000:]}")
            try:
                with urllib.request.urlopen(f"{base}/health", timeout=2) as resp:
                    if resp.status == 200:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"mlflow ui did not answer in 60 s:\n{log.read_text()[-3000:]}")
            time.sleep(0.3)
        yield base
    finally:
        _stop(proc)


class _GridCells(HTMLParser):
    """The text inside each ``role="gridcell"`` element (the runs table's cells)."""

    VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta",
            "source", "track", "wbr"}

    def __init__(self):
        super().__init__()
        self.stack: list[bool] = []
        self.cells: list[str] = []

    def handle_starttag(self, tag, attrs):
        if tag in self.VOID:
            return
        is_cell = dict(attrs).get("role") == "gridcell"
        if is_cell:
            self.cells.append("")
        self.stack.append(is_cell)

    def handle_endtag(self, tag):
        if tag not in self.VOID and self.stack:
            self.stack.pop()

    def handle_data(self, data):
        if any(self.stack):
            self.cells[-1] += data


def _visible_text(dom: str) -> str:
    text = re.sub(r"<(script|style)\b.*?</\1>", " ", dom, flags=re.S | re.I)
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", text))


def _page(url: str, profile: Path, budget_ms: int) -> str:
    """The DOM of ``url`` in a fresh headless Chromium profile (a first-time user) after
    ``budget_ms`` of virtual time."""
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", "--disable-dev-shm-usage", "--disable-extensions",
           "--window-size=1400,1000", f"--user-data-dir={profile}",
           f"--virtual-time-budget={budget_ms}", "--dump-dom", url]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, f"chromium failed ({result.returncode}):\n{result.stderr[-3000:]}"
    return result.stdout


def _landing(url: str, tmp_path: Path) -> tuple[str, str]:
    """What a first-time user sees at ``url``: (visible text, DOM), waiting for the experiment
    page to have rendered either the runs table or the GenAI overview (one retry, longer)."""
    for attempt, budget_ms in enumerate((15_000, 40_000)):
        dom = _page(url, tmp_path / f"chromium-profile-{attempt}", budget_ms)
        text = _visible_text(dom)
        if RUN_NAME in text or GENAI_ONBOARDING in text:
            break
    return text, dom


def test_printed_url_opens_the_runs_table_in_a_browser(store, ui_server, tmp_path):
    uri, experiment_id, _ = store
    printed = subprocess.run(
        [sys.executable, "-m", "pipeline.mlflow_ui", "--tracking-uri", uri, "--base-url", ui_server],
        capture_output=True, text=True, timeout=120, env=_quiet_env(),
        cwd=Path(mlflow_ui.__file__).resolve().parent.parent)
    assert printed.returncode == 0, printed.stderr[-3000:]
    url = _url_of(printed.stdout, EXPERIMENT)
    assert url == f"{ui_server}/#/experiments/{experiment_id}/runs"

    text, dom = _landing(url, tmp_path)
    assert GENAI_ONBOARDING not in text, f"{url} opens the GenAI overview:\n{text[:2000]}"
    assert EXPERIMENT in text, f"{url} does not show the experiment:\n{text[:2000]}"
    parser = _GridCells()
    parser.feed(dom)
    assert any(RUN_NAME in cell for cell in parser.cells), (
        f"{url}: the run {RUN_NAME!r} is not a cell of a runs table; "
        f"cells {parser.cells[:20]}; page text:\n{text[:2000]}")


def test_bare_experiment_url_opens_the_genai_overview(store, ui_server, tmp_path):
    """Why the printed link names ``/runs``: MLflow 3's bare experiment URL lands a first-time
    user on the GenAI overview even with the ``custom_model_development`` tag (also shows that
    the check above tells the two pages apart). If this fails after an MLflow upgrade, the
    bare URL may open the runs table again."""
    _, experiment_id, _ = store
    text, _ = _landing(f"{ui_server}/#/experiments/{experiment_id}", tmp_path)
    assert GENAI_ONBOARDING in text and RUN_NAME not in text, text[:2000]
