"""Data out: a recording (MCAP, or a rosbag2 folder) as tables, CSV files or one Parquet file.

    aecom export out/demo/recording.mcap --csv out/demo/csv        # one CSV per topic
    aecom export out/demo/recording.mcap --parquet out/demo/run.parquet
    aecom export out/demo/recording.mcap --csv csv --topic /aecom/tendons --topic /aecom/truth

Every message of every topic (or of the --topic ones) is decoded with the schema stored in the
file (`mcap_ros2`) and flattened into one row: `log_time_s` (the message's log time: seconds of the
board clock), then each field by its dotted path, arrays by index (`header.stamp.sec`,
`pose.position.x`, `torque_nm.0` ... `torque_nm.3`, `transforms.0.child_frame_id`). A topic
is one table; a row lacking a column (a shorter array) has it empty (CSV) or null (Parquet).

- CSV: `DIR/<topic>.csv`, the topic's slashes as `__` (`aecom__tendons.csv`), a header row.
- Parquet (pyarrow): one file in long form, a `topic` column first and the union of the
  topics' columns (null where a topic has no such field); read one topic back with
  `pyarrow.parquet.read_table(FILE, filters=[("topic", "=", "/aecom/tendons")])` or pandas.

A recording cut short (a killed recorder) is read up to its last complete chunk, as by
`aecom replay`; the command says so. Notebooks: `aecom.api.load(recording)`.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from mcap_ros2.decoder import DecoderFactory

from host_daemon.api import ScanResult, iter_messages, resolve_paths
from protocol.argtypes import existing_path, new_dir, new_file, validator

Scalar = bool | int | float | str | None
#: the first column of every table
TIME_COLUMN = "log_time_s"


@dataclass
class Tables:
    """A recording as tables: topic -> column -> values (one list per column, rows aligned),
    plus what the reader found (`scan`: complete, chunks, messages, error)."""

    columns: dict[str, dict[str, list[Scalar]]] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)
    scan: ScanResult = field(default_factory=ScanResult)

    def rows(self, topic: str) -> int:
        cols = self.columns.get(topic, {})
        return len(cols[TIME_COLUMN]) if cols else 0

    def arrays(self, topic: str) -> dict[str, np.ndarray]:
        """One topic as numpy arrays: numbers and bools as float64 / bool / int64 (an empty
        cell as NaN), anything else as an object array."""
        return {k: as_array(v) for k, v in self.columns.get(topic, {}).items()}


def as_array(values: list[Scalar]) -> np.ndarray:
    """A column as the tightest numpy array: bool, int64, float64 (None -> NaN) or object."""
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present) and len(present) == len(values):
        return np.asarray(values, dtype=bool)
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        if len(present) == len(values):
            return np.asarray(values, dtype=np.int64)
        return np.asarray([math.nan if v is None else v for v in values], dtype=float)
    if present and all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return np.asarray([math.nan if v is None else v for v in values], dtype=float)
    return np.asarray(values, dtype=object)


def flatten(obj: Any, prefix: str = "") -> Iterator[tuple[str, Scalar]]:
    """(dotted path, value) of every leaf of a decoded message (`mcap_ros2` namespaces,
    lists and tuples by index; bytes as hex)."""
    if isinstance(obj, SimpleNamespace):
        names = getattr(obj, "__slots__", None) or list(vars(obj))
        for name in names:
            yield from flatten(getattr(obj, name), f"{prefix}{name}.")
    elif isinstance(obj, list | tuple | np.ndarray):
        for i, v in enumerate(obj):
            yield from flatten(v, f"{prefix}{i}.")
    elif isinstance(obj, bytes | bytearray):
        yield prefix[:-1], bytes(obj).hex()
    elif isinstance(obj, bool | int | float | str) or obj is None:
        yield prefix[:-1], obj
    elif isinstance(obj, np.generic):
        yield prefix[:-1], obj.item()
    else:
        yield prefix[:-1], str(obj)


def read_tables(recording: str | Path, topics: Iterable[str] | None = None) -> Tables:
    """Every message of `recording` (or of `topics`) decoded and flattened, one table per
    topic; FileNotFoundError when there is no recording there."""
    mcap_path, _ = resolve_paths(recording)
    if not mcap_path.exists():
        raise FileNotFoundError(f"no recording at {recording} (looked for {mcap_path})")
    wanted = set(topics) if topics is not None else None
    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    out = Tables()
    for schema, channel, message in iter_messages(mcap_path, out.scan):
        topic = channel.topic
        if (wanted is not None and topic not in wanted) or schema is None:
            continue
        dec = decoders.get(schema.id)
        if dec is None:
            dec = factory.decoder_for(channel.message_encoding, schema)
            if dec is None:
                continue
            decoders[schema.id] = dec
        out.schemas[topic] = schema.name
        cols = out.columns.setdefault(topic, {TIME_COLUMN: []})
        n = len(cols[TIME_COLUMN])
        cols[TIME_COLUMN].append(message.log_time * 1e-9)
        for key, value in flatten(dec(message.data)):
            col = cols.get(key)
            if col is None:
                col = cols[key] = [None] * n
            col.append(value)
        for col in cols.values():  # a column this message did not have
            if len(col) == n:
                col.append(None)
    return out


def csv_name(topic: str) -> str:
    """`/aecom/tendons` -> `aecom__tendons.csv`."""
    return (topic.strip("/").replace("/", "__") or "root") + ".csv"


def write_csv(tables: Tables, out_dir: Path) -> list[Path]:
    """One CSV per topic into `out_dir` (created); the paths written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for topic, cols in tables.columns.items():
        path = out_dir / csv_name(topic)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            w.writerows(zip(*cols.values(), strict=True))
        written.append(path)
    return written


def write_parquet(tables: Tables, path: Path) -> Path:
    """All topics into one Parquet file, long form (`topic` first, the union of the columns)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = []
    for topic, cols in tables.columns.items():
        n = tables.rows(topic)
        parts.append(pa.table({"topic": pa.array([topic] * n, pa.string()),
                               **{k: _arrow_column(v) for k, v in cols.items()}}))
    if not parts:
        table = pa.table({"topic": pa.array([], pa.string()),
                          TIME_COLUMN: pa.array([], pa.float64())})
    else:
        table = pa.concat_tables(parts, promote_options="permissive")
    pq.write_table(table, path)
    return path


def _arrow_column(values: list[Scalar]) -> Any:
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.array(values, pa.bool_())
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, pa.int64())
    if present and all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return pa.array([None if v is None else float(v) for v in values], pa.float64())
    return pa.array([None if v is None else str(v) for v in values], pa.string())


@validator("a topic name starting with /, e.g. /aecom/tendons")
def topic_name(text: str) -> str:
    """--topic: an MCAP topic."""
    if not text.startswith("/") or len(text) < 2 or any(c.isspace() for c in text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a topic (like /aecom/tendons)")
    return text


def add_subparser(sub: Any) -> None:
    """`aecom export` on `aecom`'s subparsers."""
    ex = sub.add_parser("export", help="a recording as CSV files or one Parquet file",
                        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ex.add_argument("recording", type=existing_path, help="a .mcap file or a rosbag2 folder")
    to = ex.add_mutually_exclusive_group(required=True)
    to.add_argument("--csv", type=new_dir, metavar="DIR", help="one CSV per topic into DIR")
    to.add_argument("--parquet", type=new_file, metavar="FILE", help="one Parquet file")
    ex.add_argument("--topic", action="append", type=topic_name, metavar="TOPIC",
                    help="only this topic (repeatable; default: all)")
    ex.set_defaults(func=cmd_export)


def cmd_export(args: argparse.Namespace) -> int:
    try:
        tables = read_tables(args.recording, args.topic)
    except (FileNotFoundError, OSError) as e:
        print(f"aecom export: {e}", file=sys.stderr)
        return 2
    if args.topic:
        missing = [t for t in args.topic if t not in tables.columns]
        if missing:
            print(f"aecom export: no messages on {', '.join(missing)} (topics: "
                  f"{', '.join(sorted(tables.columns)) or 'none'})", file=sys.stderr)
            return 2
    if args.csv is not None:
        written = write_csv(tables, Path(args.csv))
    else:
        written = [write_parquet(tables, Path(args.parquet))]
    scan = tables.scan
    state = "complete" if scan.complete else (
        f"truncated, read up to its last complete chunk ({scan.error})")
    rows = sum(tables.rows(t) for t in tables.columns)
    print(f"{args.recording}: {rows} messages on {len(tables.columns)} topics, {state}")
    for p in written:
        print(p)
    return 0
