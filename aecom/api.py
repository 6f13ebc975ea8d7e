"""The notebook API: run a scenario, load a recording, get numpy arrays (or pandas frames).

    from aecom import api
    run = api.run("demo", seed=3)               # board + daemon as processes, as `aecom run`
    run.result["metrics"]["tracking_rmse_deg"]  # result.json
    run.series["theta_rad"], run.series["torque_nm"]   # numpy arrays, (N,) and (N, 4)
    run.dataframe()                             # pandas.DataFrame (needs pandas)
    rec = api.load(run.out / "recording.mcap")  # or any recording, a rosbag2 folder too
    rec.topics                                  # ['/aecom/controller', '/aecom/tendons', ...]
    rec.arrays("/aecom/tendons")["torque_nm.0"] # one column, numpy
    rec.dataframe("/aecom/tendons")             # pandas (needs pandas)
    rec.replay["controller.theta"]              # the arrays `aecom replay` draws from

`run` starts `aecom run SCENARIO --seed SEED --out OUT` as a process (the same launcher, the
same files), so a notebook's run is exactly a command line's; it raises `RunFailed` (with the
reason and the launcher's last lines) when the run fails. Without `out` the run goes to a new
temporary folder, kept (its path is `run.out`). `load` reads what `aecom export` reads
(`aecom.export.read_tables`). pandas is optional: only `dataframe()` needs it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aecom.export import Tables, read_tables
from aecom.series import load_series, load_truth

__all__ = ["Recording", "RunFailed", "RunResult", "load", "run"]


class RunFailed(RuntimeError):
    """A scenario run that did not finish `ok`: the reason and where its files are."""

    def __init__(self, message: str, result: dict[str, Any] | None, out: Path) -> None:
        super().__init__(message)
        self.result = result
        self.out = out


def _dataframe(columns: dict[str, np.ndarray]) -> Any:
    """A pandas DataFrame of 1-d columns; (N, k) arrays become columns NAME_0 .. NAME_k-1."""
    try:
        import pandas as pd
    except ImportError:
        raise ImportError("dataframe() needs pandas: pip install pandas (the arrays need "
                          "nothing more)") from None
    flat: dict[str, Any] = {}
    for k, v in columns.items():
        if v.ndim == 2:
            for j in range(v.shape[1]):
                flat[f"{k}_{j}"] = v[:, j]
        else:
            flat[k] = v
    return pd.DataFrame(flat)


@dataclass
class RunResult:
    """One scenario run: `result` (its result.json), `series` (the daemon's view sampled at
    50 Hz of board time: series.json as arrays), `truth` (the emulated board's ground truth as
    arrays, None on a real board) and `out`, the folder with run.png and recording.mcap."""

    result: dict[str, Any]
    series: dict[str, np.ndarray]
    truth: dict[str, np.ndarray] | None
    out: Path

    @property
    def recording(self) -> Path:
        return self.out / "recording.mcap"

    def dataframe(self) -> Any:
        """The series as a pandas DataFrame (vectors split: torque_nm_0 .. torque_nm_3)."""
        return _dataframe(self.series)


def run(scenario: str, *, seed: int = 1, out: str | Path | None = None,
        port: str | None = None, config: str | Path | None = None, realtime: bool = False,
        verbose: bool = False, timeout_s: float = 3600.0) -> RunResult:
    """Runs one scenario (a name of `aecom list`) as `aecom run` does and returns its result
    and series; `port` a real board's, `config` a daemon TOML; `verbose` prints the
    launcher's progress lines."""
    root = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix=f"aecom-{scenario}-"))
    cmd = [sys.executable, "-m", "aecom.cli", "run", scenario, "--seed", str(seed), "--out",
           str(root)]
    if port is not None:
        cmd += ["--port", port]
    if config is not None:
        cmd += ["--config", str(config)]
    if realtime:
        cmd.append("--realtime")
    proc = subprocess.run(cmd, stdout=None if verbose else subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, timeout=timeout_s)
    where = root / scenario
    result_path = where / "result.json"
    result = json.loads(result_path.read_text()) if result_path.exists() else None
    if proc.returncode != 0 or result is None or result.get("status") != "ok":
        tail = "\n".join(((proc.stdout or "") + (proc.stderr or "")).splitlines()[-5:])
        why = (result or {}).get("reason") or f"aecom run exited with {proc.returncode}"
        raise RunFailed(f"{scenario} (seed {seed}): {why}\n{tail}", result, where)
    return RunResult(result=result, series=load_series(where / "series.json"),
                     truth=load_truth(where / "truth.jsonl"), out=where)


@dataclass
class Recording:
    """A loaded recording: every topic as a table (`arrays`, `dataframe`), and the arrays
    `aecom replay` draws its figures from (`replay`, loaded on first use)."""

    path: Path
    tables: Tables
    _replay: dict[str, np.ndarray] | None = field(default=None, repr=False)

    @property
    def topics(self) -> list[str]:
        return sorted(self.tables.columns)

    @property
    def complete(self) -> bool:
        """False for a recording cut short (read up to its last complete chunk)."""
        return self.tables.scan.complete

    def arrays(self, topic: str) -> dict[str, np.ndarray]:
        """One topic's columns as numpy arrays (`log_time_s` first; KeyError if absent)."""
        if topic not in self.tables.columns:
            raise KeyError(f"no topic {topic!r} in {self.path} (topics: {self.topics})")
        return self.tables.arrays(topic)

    def dataframe(self, topic: str) -> Any:
        """One topic as a pandas DataFrame (needs pandas)."""
        return _dataframe(self.arrays(topic))

    @property
    def replay(self) -> dict[str, np.ndarray]:
        if self._replay is None:
            from aecom.replay import load_recording

            self._replay = load_recording(self.path)
        return self._replay


def load(recording: str | Path) -> Recording:
    """A recording (`.mcap` file or rosbag2 folder) for a notebook; FileNotFoundError if none."""
    path = Path(recording)
    return Recording(path=path, tables=read_tables(path))
