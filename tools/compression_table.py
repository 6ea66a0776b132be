"""Compares file sizes for each sequence folder (mesh.obj + anim.pc2 + meta.json):
the raw PC2 cache, rigmo's skinned .glb (default and --quantize), and a glTF morph-target
encoding of the same cache (one target per frame, float32 deltas, STEP weights), which is
written here for real (no glTF library needed) so its size is measured, not estimated.

Usage: python tools/compression_table.py RIGMO_BINARY SEQUENCE_DIR...
Prints a Markdown table. numpy is the only dependency. The .glb files carry the mesh
(positions, normals, triangles) as well; the PC2 column is the cache alone, without its
mesh.obj.
"""

import json
import os
import struct
import subprocess
import sys
import tempfile

import numpy as np


def read_pc2(path):
    with open(path, "rb") as f:
        _magic, _version, n, _start, _rate, t = struct.unpack("<12siiffi", f.read(32))
        data = np.frombuffer(f.read(), dtype="<f4").reshape(t, n, 3)
    return data


def read_obj_faces(path):
    faces = []
    with open(path) as f:
        for line in f:
            if line.startswith("f "):
                idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                for k in range(1, len(idx) - 1):
                    faces.append((idx[0] - 1, idx[k] - 1, idx[k + 1] - 1))
    return np.asarray(faces, dtype=np.uint32)


def morph_glb(frames, faces, fps):
    """A .glb: base mesh = frame 0, target t = frame t - frame 0, weights keyed per frame."""
    t, n, _ = frames.shape
    bin_parts, views, accessors = [], [], []

    def add(arr, kind, comp, target=None, minmax=False):
        raw = arr.tobytes()
        offset = sum(len(b) for b in bin_parts)
        pad = (-len(raw)) % 4
        bin_parts.append(raw + b"\0" * pad)
        v = {"buffer": 0, "byteOffset": offset, "byteLength": len(raw)}
        if target:
            v["target"] = target
        views.append(v)
        count = arr.shape[0]
        a = {"bufferView": len(views) - 1, "componentType": comp, "count": count, "type": kind}
        if minmax:
            a["min"] = arr.min(axis=0).tolist() if arr.ndim > 1 else [float(arr.min())]
            a["max"] = arr.max(axis=0).tolist() if arr.ndim > 1 else [float(arr.max())]
        accessors.append(a)
        return len(accessors) - 1

    base = frames[0].astype("<f4")
    pos = add(base, "VEC3", 5126, 34962, True)
    idx = add(faces.reshape(-1).astype("<u4"), "SCALAR", 5125, 34963)
    targets = [{"POSITION": add((frames[k] - frames[0]).astype("<f4"), "VEC3", 5126, 34962, True)} for k in range(1, t)]
    times = add(np.arange(t, dtype="<f4") / fps, "SCALAR", 5126, None, True)
    weights = np.zeros((t, t - 1), dtype="<f4")
    for k in range(1, t):
        weights[k, k - 1] = 1.0
    wacc = add(weights.reshape(-1), "SCALAR", 5126)
    doc = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": pos}, "indices": idx, "targets": targets}],
                    "weights": [0.0] * (t - 1)}],
        "animations": [{"samplers": [{"input": times, "output": wacc, "interpolation": "STEP"}],
                        "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}],
        "accessors": accessors, "bufferViews": views,
        "buffers": [{"byteLength": sum(len(b) for b in bin_parts)}],
    }
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * ((-len(js)) % 4)
    binary = b"".join(bin_parts)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(binary), b"BIN\0") + binary)


def main():
    rigmo, dirs = sys.argv[1], sys.argv[2:]
    print("| sequence | N | T | PC2 bytes | morph-target .glb | rigmo .glb | ratio vs PC2 | rigmo .glb --quantize | ratio vs PC2 | vs morph glb |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for d in dirs:
            name = os.path.basename(os.path.normpath(d))
            frames = read_pc2(os.path.join(d, "anim.pc2"))
            faces = read_obj_faces(os.path.join(d, "mesh.obj"))
            fps = json.load(open(os.path.join(d, "meta.json"))).get("fps", 30)
            pc2 = os.path.getsize(os.path.join(d, "anim.pc2"))
            morph = len(morph_glb(frames, faces, fps))
            sizes = []
            for extra in ([], ["--quantize"]):
                out = os.path.join(tmp, f"{name}{len(extra)}.glb")
                subprocess.run([rigmo, "convert", os.path.join(d, "anim.pc2"), "--fps", str(fps), "-q", "-o", out] + extra,
                               check=True, stdout=subprocess.DEVNULL)
                sizes.append(os.path.getsize(out))
            t, n, _ = frames.shape
            print(f"| {name} | {n} | {t} | {pc2} | {morph} | {sizes[0]} | {pc2 / sizes[0]:.1f}x | {sizes[1]} | "
                  f"{pc2 / sizes[1]:.1f}x | {morph / sizes[1]:.1f}x |")


if __name__ == "__main__":
    main()
