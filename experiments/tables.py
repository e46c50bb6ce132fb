"""Results as data: rows written as CSV and JSON, with their provenance, atomically."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from beamtracer import provenance

from beamtracer.common import atomic_write_text


def write_rows(out: Path, stem: str, rows: list[dict], settings: dict) -> None:
    """``out/<stem>.csv`` and ``out/<stem>.json`` from ``rows``, and ``out/meta.json``.

    Nested values (dicts, lists) go into the CSV as JSON text; the JSON file
    keeps them as they are.
    """
    flat = [{k: (json.dumps(v) if isinstance(v, (dict, list)) else v) for k, v in r.items()} for r in rows]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for r in flat for k in r)))  # every row's columns
    w.writeheader()
    w.writerows(flat)
    atomic_write_text(out / f"{stem}.csv", buf.getvalue())
    atomic_write_text(out / f"{stem}.json", json.dumps(rows, indent=2) + "\n")
    atomic_write_text(out / "meta.json", json.dumps(provenance.meta(settings), indent=2) + "\n")
