"""`aecom sweep --dask`: the same jobs on a Dask LocalCluster give the local pool's rows.

Skipped when Dask distributed is not installed (the `[dask]` extra), unless
AECOM_REQUIRE_DASK=1 (then its absence fails)."""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import pytest

from aecom import sweep

HAVE_DASK = importlib.util.find_spec("distributed") is not None
REQUIRED = os.environ.get("AECOM_REQUIRE_DASK") == "1"

pytestmark = pytest.mark.skipif(not HAVE_DASK and not REQUIRED,
                                reason="Dask distributed not installed (pip install -e '.[dask]')")


def _rows(out: Path) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = json.loads((out / "samples.json").read_text())
    return [{k: r[k] for k in ("sample", "seed", "params", "status", "metrics")} for r in rows]


def test_a_sweep_on_a_local_dask_cluster_matches_the_local_pool(tmp_path: Path) -> None:
    assert HAVE_DASK, "AECOM_REQUIRE_DASK=1 but Dask distributed is not installed"
    kw = {"samples": 2, "seeds": 1, "first_seed": 3, "jobs": 2}
    pool = sweep.run_sweep("determinism", out=tmp_path / "pool", **kw)  # type: ignore[arg-type]
    # one worker thread in this process (the runs' board and scenario processes are its
    # children all the same); `aecom sweep --dask local` uses worker processes
    on_dask = sweep.run_sweep("determinism", out=tmp_path / "dask", dask="local:1",
                              dask_processes=False, **kw)  # type: ignore[arg-type]
    assert pool["ok"] == on_dask["ok"] == 2, (pool["failed"], on_dask["failed"])
    rows = _rows(tmp_path / "dask")
    assert rows == _rows(tmp_path / "pool")
    assert [r["sample"] for r in rows] == [0, 1] and rows[0]["params"] != rows[1]["params"]
    assert rows[0]["metrics"], "no metric came back"
    for k in (0, 1):  # the worker ran each in its own folder, with its own board params
        assert (tmp_path / "dask" / f"sample{k:03d}" / "seed3" / "result.json").is_file()
    assert on_dask["bands"] == pool["bands"]


def test_an_unreachable_scheduler_is_a_one_line_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    assert HAVE_DASK, "AECOM_REQUIRE_DASK=1 but Dask distributed is not installed"
    from aecom.cli import main

    monkeypatch.setattr(sweep, "DASK_CONNECT_TIMEOUT_S", 1.0)
    rc = main(["sweep", "determinism", "--samples", "1", "--dask", "tcp://127.0.0.1:9",
               "--out", str(tmp_path / "sw")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "Dask scheduler tcp://127.0.0.1:9" in err[0], err
