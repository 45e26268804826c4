"""Links to each experiment's runs table in the MLflow UI (printed by ``make ui``).

MLflow 3's UI opens ``#/experiments/<id>`` on whatever its workflow switch (top of the side bar,
"GenAI" or "Machine learning") says, and a fresh browser starts on GenAI: the experiment opens on
the GenAI overview ("Send your first trace to MLflow") whatever the ``mlflow.experimentKind`` tag
says. ``#/experiments/<id>/runs`` is the runs table in either mode, so that is the link printed.

    python -m pipeline.mlflow_ui [--tracking-uri URI] [--base-url URL]

The store defaults to ``MLFLOW_TRACKING_URI`` if set, else the project's sqlite database at the
repository root (where ``make run`` logs); the UI's address to ``http://127.0.0.1:5000`` (``make
ui``). Only reads the store: a sqlite database that does not exist is not created.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import NamedTuple

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_TRACKING_URI = f"sqlite:///{REPO_ROOT / 'mlflow.db'}"
DEFAULT_BASE_URL = "http://127.0.0.1:5000"


class ExperimentLink(NamedTuple):
    name: str
    experiment_id: str
    url: str


def tracking_uri() -> str:
    """The store to read: ``MLFLOW_TRACKING_URI`` if set, else the project's sqlite database."""
    return os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI


def runs_table_url(base_url: str, experiment_id: str) -> str:
    """The UI's runs table of an experiment: ``<base>/#/experiments/<id>/runs``."""
    return f"{base_url.rstrip('/')}/#/experiments/{experiment_id}/runs"


def sqlite_path(uri: str) -> Path | None:
    """The database file of a ``sqlite:///`` URI (relative to the working directory where the
    URI is relative, as SQLAlchemy reads it); None for any other store or an in-memory one."""
    if not uri.startswith("sqlite:///"):
        return None
    path = uri.removeprefix("sqlite:///").split("?", 1)[0]
    return Path(path) if path and path != ":memory:" else None


def experiment_links(uri: str | None = None, base_url: str = DEFAULT_BASE_URL) -> list[ExperimentLink]:
    """The active experiments of the store ``uri`` (default: ``tracking_uri()``), oldest first,
    each with its runs-table URL under ``base_url``. MLflow's own empty ``Default`` experiment
    (which every store has) is left out; with it holding runs, it is listed like the others.
    A sqlite database that does not exist gives ``[]`` and is not created."""
    uri = uri or tracking_uri()
    db = sqlite_path(uri)
    if db is not None and not db.is_file():
        return []
    from mlflow.entities import ViewType
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    experiments = client.search_experiments(view_type=ViewType.ACTIVE_ONLY,
                                            order_by=["creation_time ASC"])
    links = []
    for exp in experiments:
        if (exp.experiment_id == "0" and exp.name == "Default"
                and not client.search_runs([exp.experiment_id], max_results=1)):
            continue
        links.append(ExperimentLink(exp.name, exp.experiment_id,
                                    runs_table_url(base_url, exp.experiment_id)))
    return links


def report(uri: str | None = None, base_url: str = DEFAULT_BASE_URL) -> str:
    """The text ``main`` prints: one line per experiment (name, runs-table URL), or why none."""
    uri = uri or tracking_uri()
    db = sqlite_path(uri)
    if db is not None and not db.is_file():
        return (f"No MLflow database at {db}, so no experiments yet: `make run` creates it and "
                "logs each training stage's runs there.")
    links = experiment_links(uri, base_url)
    if not links:
        return (f"No experiments in the MLflow store {uri} yet: `make run` creates them "
                "(each training stage logs its runs there).")
    width = max(len(link.name) for link in links)
    lines = [f"Runs tables in the MLflow UI ({uri}):"]
    lines += [f"  {link.name:<{width}}  {link.url}" for link in links]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipeline.mlflow_ui", description=__doc__.split("\n")[0])
    parser.add_argument("--tracking-uri", default=None,
                        help="the store to list (default: $MLFLOW_TRACKING_URI, else "
                             f"{DEFAULT_TRACKING_URI})")
    parser.add_argument("--base-url", default=DEFAULT_BASE_URL,
                        help=f"where the UI is served (default: {DEFAULT_BASE_URL})")
    args = parser.parse_args(argv)
    # a closed network: no telemetry calls home from the client (the Makefile exports it too)
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    try:
        text = report(args.tracking_uri, args.base_url)
    except Exception as err:  # an unreachable server, a store of another MLflow version, ...
        print(f"Cannot list the experiments of {args.tracking_uri or tracking_uri()}: "
              f"{type(err).__name__}: {err}", file=sys.stderr)
        return 1
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
