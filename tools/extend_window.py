#!/usr/bin/env python3
"""Lengthen the window of saved RigMo-VAE weights so `rigmo train --frames T --resume` can
fine-tune them on longer windows.

The motion branch's learned frame embedding has T-1 rows; the new rows start as copies of
the last trained row (the nearest time step), everything else is kept. Writes MODEL in
place (through a temporary file) and updates MODEL.json's "frames".

    python3 tools/extend_window.py models/rigmo-cpu.safetensors 10
"""
import json
import os
import struct
import sys

import numpy as np

NAME = "motion.frame.frame_embedding"


def read_safetensors(path):
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    body = data[8 + n :]
    tensors = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        if info["dtype"] != "F32":
            sys.exit(f"{path}: {name} is {info['dtype']}, expected F32")
        a, b = info["data_offsets"]
        tensors[name] = np.frombuffer(body[a:b], dtype="<f4").reshape(info["shape"])
    return tensors


def write_safetensors(path, tensors):
    header, offset, blobs = {}, 0, []
    for name in sorted(tensors):
        raw = np.ascontiguousarray(tensors[name], dtype="<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(tensors[name].shape), "data_offsets": [offset, offset + len(raw)]}
        offset += len(raw)
        blobs.append(raw)
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(text)) + text + b"".join(blobs))
    os.replace(tmp, path)


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    path, frames = sys.argv[1], int(sys.argv[2])
    tensors = read_safetensors(path)
    if NAME not in tensors:
        sys.exit(f"{path}: no {NAME}; not RigMo-VAE weights")
    emb = tensors[NAME]
    rows = frames - 1
    if rows < emb.shape[0]:
        sys.exit(f"{path}: window is already {emb.shape[0] + 1} frames; cannot shorten to {frames}")
    extra = np.repeat(emb[-1:], rows - emb.shape[0], axis=0)
    tensors[NAME] = np.concatenate([emb, extra], axis=0)
    write_safetensors(path, tensors)
    cfg_path = os.path.splitext(path)[0] + ".json"
    cfg = json.load(open(cfg_path))
    cfg["frames"] = frames
    with open(cfg_path + ".tmp", "w") as f:
        json.dump(cfg, f, indent=2)
    os.replace(cfg_path + ".tmp", cfg_path)
    print(f"{path}: frame embedding {emb.shape[0]} -> {rows} rows; {cfg_path}: frames {frames}")


if __name__ == "__main__":
    main()
