"""Large test caches for the solver, as mesh.obj + anim.pc2 + meta.json folders.

The shared sequences have at most 7,214 vertices; the held-out set goes to about 40,000.
These make larger ones to measure the solver on (the session-11 note on issue 6 used
them to compare the coarse-to-fine search with a full-resolution one):

    python3 tools/large_caches.py subdivide SEQ_DIR OUT_DIR LEVELS
        Midpoint-subdivides a sequence LEVELS times: each triangle becomes four, and each
        new vertex follows the midpoint of its edge in every frame, so the motion is the
        original's on a denser mesh (fox_run twice: 8,640 vertices).
    python3 tools/large_caches.py sheet OUT_DIR [--side 200] [--frames 120]
        A side×side grid sheet (40,000 vertices by default) bent by a chain of 6 joints
        with smooth Gaussian weights, plus a small non-rigid ripple.
    python3 tools/large_caches.py jelly OUT_DIR [--frames 80]
        A 10,000-vertex UV sphere that squashes, wobbles and hops like a soft body.
    python3 tools/large_caches.py transform SEQ_DIR OUT_DIR [--scale 1] [--offset 0]
        The sequence with every position multiplied by SCALE, then moved by OFFSET along
        every axis, and rounded to float32 again: the same motion with the input's last
        bits changed, as a re-export in other units changes them (the README's spread of
        E_RMS across such copies). mesh.obj keeps 9 significant digits.

Every output is deterministic. Only numpy is needed (tools/requirements.txt has it).
"""
import argparse
import json
import os
import struct

import numpy as np

from compression_table import read_obj_faces, read_pc2


def read_sequence(d):
    """Triangles [F, 3] (polygons fanned) and frames [T, N, 3], read with the readers
    compression_table.py already has."""
    frames = read_pc2(os.path.join(d, "anim.pc2")).astype(np.float64)
    triangles = read_obj_faces(os.path.join(d, "mesh.obj")).astype(np.int64)
    if triangles.size and triangles.max() >= frames.shape[1]:
        raise SystemExit(f"{d}: mesh.obj indexes vertex {triangles.max() + 1}, anim.pc2 has {frames.shape[1]}")
    return triangles, frames


def write_sequence(d, triangles, frames, rest=None, fps=30.0, digits=None):
    """Writes frames [T, N, 3] and triangles [F, 3]; mesh.obj holds `rest` [N, 3] (the
    first frame where none is given), with 6 decimals or `digits` significant digits."""
    os.makedirs(d, exist_ok=True)
    t, n, _ = frames.shape
    with open(os.path.join(d, "anim.pc2"), "wb") as f:
        f.write(b"POINTCACHE2\0" + struct.pack("<iiffi", 1, n, 0.0, 1.0, t))
        f.write(frames.astype("<f4").tobytes())
    with open(os.path.join(d, "mesh.obj"), "w") as f:
        line = "v %.6f %.6f %.6f\n" if digits is None else f"v %.{digits}g %.{digits}g %.{digits}g\n"
        for p in frames[0] if rest is None else rest:
            f.write(line % tuple(p))
        for a, b, c in triangles + 1:
            f.write(f"f {a} {b} {c}\n")
    with open(os.path.join(d, "meta.json"), "w") as f:
        json.dump({"fps": fps}, f)
    print(f"{d}: {n} vertices, {t} frames, {n * t} vertex-frames")


def subdivide(frames, triangles):
    """One midpoint subdivision of every frame: new vertices at edge midpoints."""
    n = frames.shape[1]
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    edges.sort(axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    inverse = inverse.ravel()  # numpy 2.0 returned it as [M, 1] for axis=0
    mid = n + inverse.reshape(3, -1).T  # [F, 3]: midpoints of edges 01, 12, 20
    frames = np.concatenate([frames, 0.5 * (frames[:, unique[:, 0]] + frames[:, unique[:, 1]])], axis=1)
    a, b, c = triangles.T
    m01, m12, m20 = mid.T
    triangles = np.concatenate([
        np.stack([a, m01, m20], 1), np.stack([m01, b, m12], 1),
        np.stack([m20, m12, c], 1), np.stack([m01, m12, m20], 1),
    ])
    return frames, triangles


def sheet(side, frame_count):
    xs, ys = np.meshgrid(np.linspace(0, 4, side), np.linspace(0, 1, side))
    rest = np.stack([xs.ravel(), ys.ravel(), np.zeros(side * side)], 1)
    joints = 6
    pivots_x = np.linspace(0, 4, joints + 1)[:-1]
    weights = np.exp(-((rest[:, :1] - pivots_x[None, :] - 0.33) ** 2) / 0.08)
    weights /= weights.sum(1, keepdims=True)
    frames = []
    for t in range(frame_count):
        angles = 0.5 * np.sin(2 * np.pi * t / 40 + np.arange(joints) * 0.7)
        rot, origin, chain = np.eye(3), np.zeros(3), []
        for j in range(joints):
            c, s = np.cos(angles[j]), np.sin(angles[j])
            local = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
            pivot = np.array([pivots_x[j], 0, 0])
            # Joint j turns about its pivot in its parent's frame.
            new_rot = rot @ local
            origin = origin + rot @ pivot - new_rot @ pivot
            rot = new_rot
            chain.append((rot.copy(), origin.copy()))
        x = np.zeros_like(rest)
        for j, (r, o) in enumerate(chain):
            x += weights[:, j:j + 1] * (rest @ r.T + o)
        x[:, 2] += 0.01 * np.sin(6 * rest[:, 1] + 0.3 * t) * np.cos(5 * rest[:, 0])
        frames.append(x)
    triangles = []
    for r in range(side - 1):
        for c in range(side - 1):
            a = r * side + c
            triangles += [[a, a + 1, a + side + 1], [a, a + side + 1, a + side]]
    return rest, np.array(frames), np.array(triangles, dtype=np.int64)


def jelly(frame_count):
    nu, nv = 100, 100
    u, v = np.meshgrid(np.linspace(0, np.pi, nu), np.linspace(0, 2 * np.pi, nv, endpoint=False), indexing="ij")
    rest = np.stack([np.sin(u) * np.cos(v), np.sin(u) * np.sin(v), np.cos(u)], -1).reshape(-1, 3)
    frames = []
    for t in range(frame_count):
        squash = 0.25 * np.sin(0.3 * t)
        x = rest * np.array([1 + squash * 0.5, 1 + squash * 0.5, 1 - squash])
        x = x + 0.08 * np.sin(3 * rest[:, [1]] + 0.4 * t) * np.array([1, 0, 0])
        x = x + 0.05 * np.sin(4 * rest[:, [0]] * rest[:, [2]] + 0.25 * t) * np.array([0, 1, 0])
        x[:, 2] += 0.3 * np.abs(np.sin(0.15 * t))
        frames.append(x)
    triangles = []
    for i in range(nu - 1):
        for j in range(nv):
            a, b = i * nv + j, i * nv + (j + 1) % nv
            triangles += [[a, b, b + nv], [a, b + nv, a + nv]]
    return rest, np.array(frames), np.array(triangles, dtype=np.int64)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="kind", required=True)
    s = sub.add_parser("subdivide")
    s.add_argument("sequence")
    s.add_argument("out")
    s.add_argument("levels", type=int)
    s = sub.add_parser("sheet")
    s.add_argument("out")
    s.add_argument("--side", type=int, default=200)
    s.add_argument("--frames", type=int, default=120)
    s = sub.add_parser("jelly")
    s.add_argument("out")
    s.add_argument("--frames", type=int, default=80)
    s = sub.add_parser("transform")
    s.add_argument("sequence")
    s.add_argument("out")
    s.add_argument("--scale", type=float, default=1.0)
    s.add_argument("--offset", type=float, default=0.0)
    args = ap.parse_args()
    if args.kind == "subdivide":
        triangles, frames = read_sequence(args.sequence)
        for _ in range(args.levels):
            frames, triangles = subdivide(frames, triangles)
        write_sequence(args.out, triangles, frames)
    elif args.kind == "transform":
        triangles, frames = read_sequence(args.sequence)
        # float64 arithmetic on the float32 input; write_sequence rounds to float32 once.
        frames = frames * args.scale + args.offset
        meta = os.path.join(args.sequence, "meta.json")
        fps = 30.0
        if os.path.exists(meta):
            with open(meta) as f:
                fps = json.load(f).get("fps", 30.0)
        write_sequence(args.out, triangles, frames, fps=fps, digits=9)
    elif args.kind == "sheet":
        rest, frames, triangles = sheet(args.side, args.frames)
        write_sequence(args.out, triangles, frames, rest)
    else:
        rest, frames, triangles = jelly(args.frames)
        write_sequence(args.out, triangles, frames, rest)


if __name__ == "__main__":
    main()
