#!/usr/bin/env python3
"""Read trajrobust shards with numpy alone, following docs/shard-format.md.

Prints a JSON summary (scenes, agents, targets, per-type and per-kind counts),
computed without the engine, after checking every checksum. The test suite runs
it against the engine's `trajrobust info --json` to keep the document honest.

usage: read_shard.py SHARD.trs [SHARD.trs ...]
"""
import json
import struct
import sys
import zlib

import numpy as np

AGENT_TYPES = ["unset", "vehicle", "pedestrian", "cyclist", "other"]
MAP_KINDS = ["lane", "road_line", "road_edge", "crosswalk", "speed_bump", "stop_sign", "driveway"]


def read_shard(path):
    """Returns (directory, {column name: numpy array mapped in place})."""
    with open(path, "rb") as f:
        head = f.read(64)
        if len(head) < 64 or head[:8] != b"TRJSHRD1":
            raise ValueError(f"{path}: not a trajrobust shard")
        version, _flags, dir_off, dir_len, dir_crc = struct.unpack_from("<IIQQI", head, 8)
        (file_size,) = struct.unpack_from("<Q", head, 40)
        if version != 1:
            raise ValueError(f"{path}: unsupported version {version}")
        f.seek(dir_off)
        raw = f.read(dir_len)
        if zlib.crc32(raw) != dir_crc:
            raise ValueError(f"{path}: directory checksum mismatch")
    directory = json.loads(raw)
    cols = {}
    for c in directory["columns"]:
        dtype, shape = np.dtype(c["dtype"]), tuple(c["shape"])
        if c["nbytes"] == 0:  # numpy cannot map zero bytes
            cols[c["name"]] = np.zeros(shape, dtype)
            continue
        arr = np.memmap(path, dtype=dtype, mode="r", offset=c["offset"], shape=shape)
        if zlib.crc32(arr.tobytes()) != c["crc32"]:
            raise ValueError(f"{path}: column {c['name']}: checksum mismatch")
        cols[c["name"]] = arr
    return directory, cols


def summarize(paths):
    out = {"shards": 0, "scenes": 0, "agents": 0, "targets": 0,
           "targets_by_type": {t: 0 for t in AGENT_TYPES},
           "map_features_by_kind": {k: 0 for k in MAP_KINDS},
           "map_points": 0, "signals": 0, "first_scenario_id": None}
    for path in paths:
        directory, cols = read_shard(path)
        out["shards"] += 1
        out["scenes"] += directory["counts"]["scenes"]
        out["agents"] += directory["counts"]["agents"]
        predict = cols["agent/predict"].astype(bool)
        out["targets"] += int(predict.sum())
        for i, name in enumerate(AGENT_TYPES):
            out["targets_by_type"][name] += int((cols["agent/type"][predict] == i).sum())
        for i, name in enumerate(MAP_KINDS):
            out["map_features_by_kind"][name] += int((cols["feature/kind"] == i).sum())
        out["map_points"] += directory["counts"]["points"]
        out["signals"] += directory["counts"]["signals"]
        if out["first_scenario_id"] is None:
            ids, b = cols["scene/id_offsets"], cols["scene/id_bytes"]
            out["first_scenario_id"] = bytes(b[ids[0]:ids[1]]).decode("ascii")
        # The CSR offsets and the first scene's valid states, checked as a reader would.
        off = cols["scene/agent_offsets"]
        assert off[0] == 0 and off[-1] == directory["counts"]["agents"] and np.all(np.diff(off.astype(np.int64)) >= 0)
        first = slice(off[0], off[1])
        valid = cols["agent/valid"][first].astype(bool)
        assert np.all(np.isfinite(cols["agent/x"][first][valid]))
    return out


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    try:
        print(json.dumps(summarize(sys.argv[1:]), indent=2))
    except (ValueError, OSError) as e:
        sys.exit(f"read_shard.py: error: {e}")
