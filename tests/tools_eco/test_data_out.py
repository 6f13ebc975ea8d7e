"""Data out: strict JSON series (null, not NaN), `aecom export` to CSV and Parquet, and the
notebook API (`aecom.api.run`, `aecom.api.load`), on one real demo run."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aecom import api
from aecom import cli as aecom_cli
from aecom.export import as_array, csv_name, flatten, read_tables
from aecom.replay import load_recording
from aecom.series import load_series, strict_json


def _no_constants(name: str) -> Any:
    raise ValueError(f"not strict JSON: {name}")


def strict_load(text: str) -> Any:
    return json.loads(text, parse_constant=_no_constants)


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> api.RunResult:
    return api.run("demo", seed=2, out=tmp_path_factory.mktemp("demo"))


def run_aecom(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = aecom_cli.main(list(argv))
        except SystemExit as e:
            code = int(e.code or 0)
    return code, out.getvalue(), err.getvalue()


def test_strict_json_writes_null_and_reads_back_nan(tmp_path: Path) -> None:
    rows = {"t_s": [0.0, 0.02], "theta_d_rad": [math.nan, 0.5],
            "ee_pos_tendon_m": [[math.nan, math.nan, math.nan], [0.0, 0.0, 0.4]],
            "slack": [[True, False, False, False]] * 2, "phase": ["init", "swing"],
            "big": [math.inf, 1.0]}
    p = tmp_path / "series.json"
    p.write_text(json.dumps(strict_json(rows), allow_nan=False))
    assert "NaN" not in p.read_text() and "null" in p.read_text()
    s = load_series(p)
    assert np.isnan(s["theta_d_rad"][0]) and s["theta_d_rad"][1] == 0.5
    assert s["ee_pos_tendon_m"].shape == (2, 3) and np.isnan(s["ee_pos_tendon_m"][0]).all()
    assert s["slack"].dtype == bool and s["t_s"].dtype == float
    assert np.isnan(s["big"][0])
    # an older file with bare NaN still reads
    p.write_text('{"t_s": [0.0], "theta_d_rad": [NaN]}')
    assert np.isnan(load_series(p)["theta_d_rad"][0])


def test_a_runs_series_json_is_strict_json(demo: api.RunResult) -> None:
    raw = strict_load((demo.out / "series.json").read_text())
    # no tendon-length model before the initialization: null, not NaN
    assert raw["ee_pos_tendon_m"][0] == [None, None, None]
    assert np.isnan(demo.series["ee_pos_tendon_m"][0]).all()
    assert np.isfinite(demo.series["ee_pos_tendon_m"][-1]).all()


def test_api_run_returns_the_result_and_the_series(demo: api.RunResult) -> None:
    assert demo.result["status"] == "ok" and demo.result["seed"] == 2
    s = demo.series
    n = len(s["t_s"])
    assert n > 500 and s["torque_nm"].shape == (n, 4) and s["theta_rad"].shape == (n,)
    assert demo.truth is not None and len(demo.truth["t_s"]) > 100
    assert demo.recording.exists()


def test_api_run_of_a_failing_scenario_raises(tmp_path: Path) -> None:
    with pytest.raises(api.RunFailed):
        api.run("demo", out=tmp_path, port=str(tmp_path / "no-such-port"))


def test_export_csv_holds_every_message_and_matches_the_replay(demo: api.RunResult,
                                                                tmp_path: Path) -> None:
    code, out, err = run_aecom("export", str(demo.recording), "--csv", str(tmp_path / "csv"))
    assert code == 0, err
    assert "complete" in out
    rec = load_recording(demo.recording)
    counts = {k[len("meta.count."):]: int(v) for k, v in rec.items()
              if k.startswith("meta.count.")}
    for topic, n in counts.items():
        with (tmp_path / "csv" / csv_name(topic)).open() as fh:
            rows = list(csv.reader(fh))
        assert len(rows) == n + 1, topic  # a header and one row per message
    with (tmp_path / "csv" / "aecom__tendons.csv").open() as fh:
        table = list(csv.DictReader(fh))
    torque = np.array([[float(r[f"torque_nm.{i}"]) for i in range(4)] for r in table])
    t = np.array([float(r["log_time_s"]) for r in table])
    order = np.argsort(t, kind="stable")
    assert np.allclose(torque[order], rec["tendons.torque_nm"])
    assert {r["mode_name"] for r in table} >= {"TORQUE"}


def test_export_parquet_long_form_reads_back_per_topic(demo: api.RunResult,
                                                        tmp_path: Path) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    path = tmp_path / "run.parquet"
    code, _, err = run_aecom("export", str(demo.recording), "--parquet", str(path))
    assert code == 0, err
    table = pq.read_table(path, filters=[("topic", "=", "/aecom/controller")])
    rec = load_recording(demo.recording)
    assert table.num_rows == int(rec["meta.count./aecom/controller"])
    theta = np.sort(np.asarray(table.column("theta").to_pylist(), dtype=float))
    assert np.allclose(theta, np.sort(rec["controller.theta"]))
    whole = pq.read_table(path)
    assert whole.column_names[:2] == ["topic", "log_time_s"]
    assert set(whole.column("topic").to_pylist()) == set(api.load(demo.recording).topics)


def test_export_of_one_topic_and_a_truncated_recording(demo: api.RunResult,
                                                        tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = demo.recording.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    code, out, err = run_aecom("export", str(cut), "--csv", str(tmp_path / "c"), "--topic",
                               "/aecom/tendons")
    assert code == 0, err
    assert "truncated" in out
    assert [p.name for p in (tmp_path / "c").iterdir()] == ["aecom__tendons.csv"]
    code, _, err = run_aecom("export", str(cut), "--csv", str(tmp_path / "d"), "--topic",
                             "/aecom/nothing")
    assert code == 2 and "no messages on /aecom/nothing" in err


def test_api_load_gives_numpy_columns(demo: api.RunResult) -> None:
    rec = api.load(demo.recording)
    assert rec.complete and "/aecom/tendons" in rec.topics
    cols = rec.arrays("/aecom/tendons")
    assert cols["torque_nm.0"].dtype == float and cols["slack.0"].dtype == bool
    assert cols["telemetry_seq"].dtype == np.int64 and cols["mode_name"].dtype == object
    assert len(cols["log_time_s"]) == len(rec.replay["tendons.t"])
    with pytest.raises(KeyError, match="no topic"):
        rec.arrays("/nope")


def test_dataframes_when_pandas_is_installed(demo: api.RunResult) -> None:
    pytest.importorskip("pandas")
    df = demo.dataframe()
    assert {"t_s", "torque_nm_0", "torque_nm_3", "theta_rad"} <= set(df.columns)
    assert len(df) == len(demo.series["t_s"])
    tf = api.load(demo.recording).dataframe("/aecom/controller")
    assert "theta" in tf.columns and len(tf) > 100


def test_flatten_and_columns() -> None:
    from types import SimpleNamespace

    msg = SimpleNamespace(a=1, b=SimpleNamespace(x=0.5, y=[1, 2]), c=b"\x01\xff")
    assert list(flatten(msg)) == [("a", 1), ("b.x", 0.5), ("b.y.0", 1), ("b.y.1", 2),
                                  ("c", "01ff")]
    assert as_array([1, None]).dtype == float and np.isnan(as_array([1, None])[1])
    assert as_array([True, False]).dtype == bool
    assert as_array(["a", None]).dtype == object
    tables = read_tables
    assert callable(tables)
