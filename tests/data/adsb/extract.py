"""Make this folder's extract of real ADS-B recordings from the ``traffic`` wheel's samples.

    python tests/data/adsb/extract.py traffic-2.13-py3-none-any.whl

(``pip download traffic==2.13 --no-deps`` fetches the wheel; nothing is imported from it.) Each
recording becomes ``<folder>_<name>.json.gz``::

    {"source": "traffic 2.13, traffic/data/samples/<folder>/<name>.json.gz",
     "icao24": "4b43ac", "callsign": "REGA1", "kind": "rotorcraft", "emitter_type": 7,
     "altitude": "geometric" | "barometric",
     "columns": ["t_s", "lat_deg", "lon_deg", "alt_m", "gs_mps", "track_deg", "vrate_mps"],
     "rows": [[...], ...]}

One row per position report: the samples are resampled (1 s or 5 s), so a row repeats the last
position until a new one comes; rows are kept where the position's own time stamp
(``last_position``, else ``timestamp``) or the position changed. Times count from the first row.
The recordings carry no ADS-B emitter category: ``emitter_type`` is what the recording is (an
air-ambulance helicopter is 7, a glider 9, a calibration or survey aircraft 1, an airliner 3).
"""

from __future__ import annotations

import gzip
import json
import math
import sys
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
FT, KT, FPM = 0.3048, 1852.0 / 3600.0, 0.3048 / 60.0

RECORDINGS = {  # sample -> (kind, emitter type)
    "ambulances/rega_zh": ("rotorcraft", 7),
    "ambulances/rega_sg": ("rotorcraft", 7),
    "ambulances/samu31": ("rotorcraft", 7),
    "gliders/cevennes": ("glider", 9),
    "gliders/franconia": ("glider", 9),
    "gliders/luberon": ("glider", 9),
    # Most calibration samples are resampled with positions interpolated and velocities that
    # do not match them (about 100 m/s apart, median): these two are not.
    "calibration/liege_sprimont": ("calibration", 1),
    "calibration/sydney": ("calibration", 1),
    "noisy/noisy_landing": ("airliner", 3),
    "noisy/noisy_spoofing": ("airliner", 3),
    # Added for held-out checks (README, "Calibration that generalises"): OpenSky state vectors
    # every 5-30 s, as a ground network delivers them.
    "gliders/alpi_italiane": ("glider", 9),
    "gliders/alto_adige": ("glider", 9),
    "gliders/danube_valley": ("glider", 9),
    "gliders/oxford_cambridge": ("glider", 9),
    "gliders/sisteron": ("glider", 9),
    "calibration/nice": ("calibration", 1),
    "surveys/georeal_fyn_island": ("survey", 1),
    "surveys/ign_fontainebleau": ("survey", 1),
    "surveys/liguria": ("survey", 1),
    "surveys/mecsek_mountains": ("survey", 1),
    "surveys/pixair_toulouse": ("survey", 1),
    # A slow patrol aircraft (17-38 m/s at 300 m) of unknown kind: emitter type 0, no category.
    "surveillance/border_control": ("patrol", 0),
}


def _rows(doc) -> list[dict]:
    if isinstance(doc, list):
        return doc
    # Column-wise: {"column": {"0": value, "1": value, ...}, ...}
    n = len(doc["timestamp"])
    return [{key: col.get(str(i)) for key, col in doc.items()} for i in range(n)]


def _num(value) -> float | None:
    return None if value is None or not math.isfinite(float(value)) else float(value)


def extract(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as zf:
        for sample, (kind, emitter) in RECORDINGS.items():
            name = f"traffic/data/samples/{sample}.json.gz"
            rows = _rows(json.loads(gzip.decompress(zf.read(name))))
            geometric = any(r.get("geoaltitude") is not None for r in rows)
            rows.sort(key=lambda r: r["timestamp"])
            out, last_key = [], None
            for r in rows:
                lat, lon = _num(r.get("latitude")), _num(r.get("longitude"))
                alt = _num(r.get("geoaltitude") if geometric else r.get("altitude"))
                if lat is None or lon is None:
                    continue
                t_ms = r.get("last_position") or r["timestamp"]
                key = (t_ms, lat, lon) if r.get("last_position") else (lat, lon)
                if key == last_key:
                    continue
                last_key = key
                gs, trk, vr = (_num(r.get(k)) for k in ("groundspeed", "track", "vertical_rate"))
                out.append([
                    t_ms / 1000.0, round(lat, 7), round(lon, 7),
                    None if alt is None else round(alt * FT, 1),
                    None if gs is None else round(gs * KT, 2),
                    None if trk is None else round(trk % 360.0, 2),
                    None if vr is None else round(vr * FPM, 2),
                ])  # fmt: skip
            out.sort(key=lambda row: row[0])
            t0 = out[0][0]
            for row in out:
                row[0] = round(row[0] - t0, 3)
            first = rows[0]
            doc = {
                "source": f"traffic 2.13, {name}",
                "icao24": first.get("icao24"),
                "callsign": first.get("callsign"),
                "kind": kind,
                "emitter_type": emitter,
                "altitude": "geometric" if geometric else "barometric",
                "columns": [
                    "t_s",
                    "lat_deg",
                    "lon_deg",
                    "alt_m",
                    "gs_mps",
                    "track_deg",
                    "vrate_mps",
                ],  # fmt: skip
                "rows": out,
            }
            target = HERE / f"{sample.replace('/', '_')}.json.gz"
            target.write_bytes(
                gzip.compress(json.dumps(doc, separators=(",", ":")).encode(), 9, mtime=0)
            )
            print(f"{target.name}: {len(out)} reports over {out[-1][0]:.0f} s")


if __name__ == "__main__":
    extract(Path(sys.argv[1]))
