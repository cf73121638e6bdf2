#!/usr/bin/env python3
"""Seed corpora for the fuzz targets (tests/fuzz/targets.cpp), from real inputs.

    tools/fuzz_seeds.py --cli BUILD/bin/trajrobust --out CORPUS

CORPUS/<target>/ gets:
  shard          generated shards (trajrobust generate), and a small one (import-sumo)
  tfrecord       the WOMD fixtures (../shared/fixtures/womd) and exported records, whole files
  scenario       Scenario payloads of those records (one of the small shard among them)
  example        tf.Example payloads (v1.0 and v1.2 exports, the fixture)
  submission     a MotionChallengeSubmission for the generated scenes
  safetensors    the shipped weights, fp32 and int8, and two small files
  sumo_net       a SUMO network; sumo_fcd  an FCD trace on the target's built-in lane
  perturbations  perturbation lists; cli  NUL-separated argument vectors
Where ../shared is absent the WOMD fixtures are left out and said so.
"""
import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import womd_records  # noqa: E402


def put(corpus, target, name, data):
    d = os.path.join(corpus, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def varint(v):
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        out.append(b | (0x80 if v else 0))
        if not v:
            return bytes(out)


def field(number, wire, payload):
    tag = varint((number << 3) | wire)
    if wire == 2:
        return tag + varint(len(payload)) + payload
    return tag + payload


def submission(scenario_ids):
    """motion_submission.proto: one object per scenario, two 16-point trajectories."""
    sub = field(2, 0, varint(1))
    for sid in scenario_ids:
        obj = field(1, 0, varint(1))
        for k in range(2):
            xs = struct.pack("<16f", *[float(i + k) for i in range(16)])
            ys = struct.pack("<16f", *[0.5 * i for i in range(16)])
            traj = field(2, 2, xs) + field(3, 2, ys)
            scored = field(1, 2, traj) + field(2, 5, struct.pack("<f", 0.6 - 0.2 * k))
            obj += field(2, 2, scored)
        sp = field(1, 2, sid.encode()) + field(2, 2, field(1, 2, obj))
        sub += field(1, 2, sp)
    return sub


def safetensors(tensors, metadata):
    """A safetensors file: u64 header length, the JSON header, the tensors' bytes."""
    header, offset, blob = {"__metadata__": metadata}, 0, b""
    for name, (dtype, shape, data) in tensors.items():
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [offset, offset + len(data)]}
        offset += len(data)
        blob += data
    text = json.dumps(header, separators=(",", ":")).encode()
    return struct.pack("<Q", len(text)) + text + blob


NET = b"""<?xml version="1.0"?>
<net version="1.9">
  <location netOffset="0,0" convBoundary="0,0,200,20"/>
  <edge id="E0" from="A" to="B" priority="1">
    <lane id="E0_0" index="0" speed="13.89" length="200" width="3.2" shape="0,-1.6 200,-1.6"/>
  </edge>
  <edge id=":B_0" function="internal">
    <lane id=":B_0_0" index="0" speed="13.89" length="10" width="3.2" shape="200,-1.6 210,-1.6"/>
  </edge>
  <tlLogic id="B" type="static" programID="0" offset="0">
    <phase duration="30" state="G"/>
    <phase duration="5" state="y"/>
  </tlLogic>
  <connection from="E0" to="F" fromLane="0" toLane="0" via=":B_0_0" tl="B" linkIndex="0" dir="s" state="O"/>
</net>
"""


def fcd(steps):
    lines = [b'<?xml version="1.0"?>', b"<fcd-export>"]
    for k in range(steps):
        t = k / 10
        lines.append(b'<timestep time="%.1f">' % t)
        lines.append(b'  <vehicle id="car" x="%.2f" y="0" angle="90.00" type="DEFAULT_VEHTYPE" speed="10" lane="e_0"/>' % (20 + 10 * t))
        lines.append(b'  <person id="ped" x="100" y="%.2f" angle="0.00" speed="1.2"/>' % (-8 + 1.2 * t))
        lines.append(b"</timestep>")
    lines.append(b"</fcd-export>")
    return b"\n".join(lines) + b"\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cli", required=True, help="a trajrobust binary")
    ap.add_argument("--out", required=True, help="the corpus folder")
    args = ap.parse_args()
    src = os.path.dirname(HERE)
    corpus = args.out
    with tempfile.TemporaryDirectory() as tmp:
        def run(*words):
            subprocess.run([args.cli, *words], check=True, stdout=subprocess.DEVNULL)

        data = os.path.join(tmp, "data")
        run("generate", "--quiet", "--out", data, "--scenes", "3", "--scenes-per-shard", "1", "--seed", "7")
        for name in sorted(os.listdir(data)):
            if name.endswith(".trs"):
                with open(os.path.join(data, name), "rb") as f:
                    put(corpus, "shard", name, f.read())
        # Small seeds beside the large real ones: a two-agent scene on one lane
        # (import-sumo of the built-in network and trace) is a shard and a
        # Scenario record of a few kB, where a generated scene is hundreds of kB;
        # each execution of the shard, tfrecord and scenario targets costs in
        # proportion to its input.
        small = os.path.join(tmp, "small")
        with open(os.path.join(tmp, "one_lane.net.xml"), "wb") as f:
            f.write(NET)
        with open(os.path.join(tmp, "two_agents.fcd.xml"), "wb") as f:
            f.write(fcd(100))
        run("import-sumo", "--quiet", "--net", os.path.join(tmp, "one_lane.net.xml"), "--fcd",
            os.path.join(tmp, "two_agents.fcd.xml"), "--stride", "1", "--out", small)
        for name in sorted(os.listdir(small)):
            if name.endswith(".trs"):
                with open(os.path.join(small, name), "rb") as f:
                    put(corpus, "shard", "small_" + name, f.read())
        records = []
        exports = [(data, "scenario", None), (data, "tf_example", "1.0"), (data, "tf_example", "1.2"), (small, "scenario", None)]
        for k, (source, fmt, version) in enumerate(exports):
            out = os.path.join(tmp, "x%d_%s" % (k, fmt))
            extra = ["--tf-example-version", version] if version else []
            run("export", "--quiet", "--data", source, "--out", out, "--format", fmt, "--perturbations", "original,late_detection", *extra)
            for folder in sorted(os.listdir(out)):
                path = os.path.join(out, folder)
                if not os.path.isdir(path):
                    continue
                for f in womd_records.record_files(path):
                    records.append((fmt, f))
        fixtures = os.path.join(src, "..", "shared", "fixtures", "womd")
        if os.path.isdir(fixtures):
            for name in sorted(os.listdir(fixtures)):
                if name.endswith(".tfrecord"):
                    records.append(("example" if "example" in name else "scenario", os.path.join(fixtures, name)))
        else:
            print("fuzz_seeds: %s is absent: no real WOMD records in the seeds" % fixtures)
        for i, (fmt, path) in enumerate(records):
            with open(path, "rb") as f:
                put(corpus, "tfrecord", "%02d.tfrecord" % i, f.read())
            for j, payload in enumerate(womd_records.read_tfrecords(path)):
                put(corpus, "scenario" if fmt == "scenario" else "example", "%02d_%02d.pb" % (i, j), payload)
        put(corpus, "submission", "generated.pb", submission(["generated-%d" % i for i in range(3)]))
        put(corpus, "submission", "empty.pb", b"")
        for name in sorted(os.listdir(os.path.join(src, "models"))):
            if name.endswith(".safetensors"):
                with open(os.path.join(src, "models", name), "rb") as f:
                    put(corpus, "safetensors", name, f.read())
        # Small safetensors files (a header and one or two tensors) for the header parser.
        put(corpus, "safetensors", "small_f32.safetensors", safetensors(
            {"w": ("F32", [2, 3], struct.pack("<6f", *range(6)))}, {"format": "pt"}))
        put(corpus, "safetensors", "small_i8.safetensors", safetensors(
            {"q": ("I8", [4], bytes([1, 255, 3, 128])), "s": ("F32", [1], struct.pack("<f", 0.5))},
            {"provenance": "fuzz seed", "trajrobust_crc32": "00000000"}))
    put(corpus, "sumo_net", "one_lane.net.xml", NET)
    put(corpus, "sumo_fcd", "two_agents.fcd.xml", fcd(100))
    put(corpus, "sumo_fcd", "short.fcd.xml", fcd(5))
    for i, text in enumerate(["original,missing_road,late_detection,noisy_heading", "noisy_heading:deg=45,sigma_deg=5",
                              "position_noise:sigma=0.5,observation_dropout:p=0.3", "map_dropout:fraction=0.5,agent_removal",
                              "history_length:k=3,velocity_noise:sigma=1"]):
        put(corpus, "perturbations", "%02d.txt" % i, text.encode())
    for i, argv in enumerate([["--data", "d", "--threads", "2", "x"], ["--data=d", "--rate", "0.5", "--quiet"],
                              ["--external", "a=python3 p.py --in {in} --out '{out}'", "--data", "d"], ["--help"],
                              ["--seed", "18446744073709551615", "--mode", "b", "--data", "d"]]):
        put(corpus, "cli", "%02d.argv" % i, b"\0".join(a.encode() for a in argv))
    print("fuzz_seeds: wrote %s" % ", ".join("%s %d" % (t, len(os.listdir(os.path.join(corpus, t)))) for t in sorted(os.listdir(corpus)) if os.path.isdir(os.path.join(corpus, t))))


if __name__ == "__main__":
    main()
