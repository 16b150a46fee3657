"""Regenerate tests/data from the reference folder it was cut from (see README.md here).

Usage: python tests/data/make_data.py REFERENCE_DIR   (REFERENCE_DIR holds rtklib/ and reference/ardupilot-sitl/)

Copies the files the tests read; the large ones are trimmed or compressed (xz), never edited:
- the two u-blox logs are cut to a prefix (whole time-tag records) that covers rtkrcv's fast-forward (1300 s) plus
  100 s of real-time playback, with their time-tag files cut to match;
- the ArduPilot SITL CSVs are xz-compressed unchanged.
"""

from __future__ import annotations

import gzip
import lzma
import shutil
import struct
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
JD = "jdesbonnet_GNSS_RTK_data_20181009"
#: rover ticks kept past the start of the rover log (ms): ::+1300 fast-forward, then 100 s in real time
ROVER_KEEP_MS = 1_400_000
#: the base is kept 30 s longer (its epochs arrive every 1 to 30 s)
BASE_MARGIN_MS = 30_000
SITL_CSVS = ("sitl_hexa_state.csv", "sitl_hexa_position_target.csv", "sitl_hexa_events.csv",
             "sitl_hexa_setpoints_sent.csv")


def read_tag(path: Path) -> tuple[bytes, int, list[tuple[int, int]]]:
    """(header incl. start time, tick_f, [(tick_ms, file_offset)]) of an RTKLIB 2.4.3 time-tag file."""
    b = path.read_bytes()
    tick_f = struct.unpack("<I", b[60:64])[0]
    recs = [struct.unpack("<II", b[i:i + 8]) for i in range(76, len(b), 8)]
    return b[:76], tick_f, recs


def cut_log(src_dir: Path, name: str, dst_dir: Path, abs_end_ms: int) -> None:
    """Keep the records up to the first one past ``abs_end_ms`` (tick_f + tick) and the data up to its offset."""
    head, tick_f, recs = read_tag(src_dir / f"{name}.tag")
    k = next(i for i, (tick, _) in enumerate(recs) if tick_f + tick > abs_end_ms)
    with gzip.open(src_dir / f"{name}.gz", "rb") as f:
        data = f.read()[:recs[k][1]]
    (dst_dir / f"{name}.xz").write_bytes(lzma.compress(data, preset=9 | lzma.PRESET_EXTREME))
    (dst_dir / f"{name}.tag").write_bytes(head + b"".join(struct.pack("<II", *r) for r in recs[:k + 1]))


def main(ref: Path) -> int:
    rtk_src, rtk_dst = ref / "rtklib", HERE / "rtklib"
    for sub in ("solutions/rnx2rtkp", "solutions/rtkrcv_tcp"):
        (rtk_dst / sub).mkdir(parents=True, exist_ok=True)
        for p in sorted((rtk_src / sub).iterdir()):
            shutil.copy(p, rtk_dst / sub / p.name)
    (rtk_dst / "conf").mkdir(parents=True, exist_ok=True)
    for name in ("rtkrcv_llh_nmea.conf", "rtkrcv_xyz_enu.conf", "rtkrcv_tcpcli.conf"):
        shutil.copy(rtk_src / "conf" / name, rtk_dst / "conf" / name)
    src, dst = rtk_src / "data" / JD, rtk_dst / "data" / JD
    dst.mkdir(parents=True, exist_ok=True)
    _, rover_tick_f, _ = read_tag(src / "rover-20181009-1221.ubx.tag")
    end = rover_tick_f + ROVER_KEEP_MS
    cut_log(src, "rover-20181009-1221.ubx", dst, end)
    cut_log(src, "base-20181009-1220.ubx", dst, end + BASE_MARGIN_MS)
    sitl_dst = HERE / "ardupilot-sitl"
    sitl_dst.mkdir(parents=True, exist_ok=True)
    for name in SITL_CSVS:
        data = (ref / "reference" / "ardupilot-sitl" / name).read_bytes()
        (sitl_dst / f"{name}.xz").write_bytes(lzma.compress(data, preset=9 | lzma.PRESET_EXTREME))
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    sys.exit(main(Path(sys.argv[1])))
