"""Two rigmo binaries (or two flag sets) converting the same sequences, in the same run.

Usage: python tools/solver_ab.py RIGMO_A RIGMO_B SEQUENCE_DIR... [--a-args "..."] [--b-args "..."]
                                 [--rounds N]
Each SEQUENCE_DIR holds anim.pc2 + mesh.obj (meta.json's fps is used when present). For
every sequence the two binaries run one after the other, A then B, `--rounds` times (the
E_RMS of a run is deterministic; the seconds are not, so each cell's time is the median
over the rounds). Prints a Markdown table of E_RMS and seconds per sequence, then the
geometric means of B/A for E_RMS (sequences where both are exact, E_RMS below 1e-4,
left out) and for time, and how many sequences B makes more than 2% worse.

The figures come from rigmo's own reports (`--report`), so nothing here re-implements a
metric.
"""

import argparse
import json
import math
import os
import shlex
import statistics
import subprocess
import tempfile


def convert(rigmo, seq, extra, tmp):
    fps = []
    meta = os.path.join(seq, "meta.json")
    if os.path.exists(meta):
        fps = ["--fps", str(json.load(open(meta)).get("fps", 30))]
    rep = os.path.join(tmp, "r.json")
    subprocess.run([rigmo, "convert", os.path.join(seq, "anim.pc2"), "-q", "-o", os.path.join(tmp, "x.glb"),
                    "--report", rep] + fps + extra, check=True, stdout=subprocess.DEVNULL)
    r = json.load(open(rep))
    return r["metrics"]["e_rms"], r["seconds"]["solve"], r["solver"]["iterations"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("sequences", nargs="+")
    ap.add_argument("--a-args", default="")
    ap.add_argument("--b-args", default="")
    ap.add_argument("--rounds", type=int, default=1)
    args = ap.parse_args()
    a_extra, b_extra = shlex.split(args.a_args), shlex.split(args.b_args)
    rows, e_logs, t_logs, worse = [], [], [], 0
    with tempfile.TemporaryDirectory() as tmp:
        for seq in args.sequences:
            runs = {"a": [], "b": []}
            for _ in range(max(1, args.rounds)):
                runs["a"].append(convert(args.a, seq, a_extra, tmp))
                runs["b"].append(convert(args.b, seq, b_extra, tmp))
            (ea, _, ia), (eb, _, ib) = runs["a"][0], runs["b"][0]
            ta = statistics.median(r[1] for r in runs["a"])
            tb = statistics.median(r[1] for r in runs["b"])
            name = os.path.basename(os.path.normpath(seq))
            ratio = ""
            if max(ea, eb) >= 1e-4:
                e_logs.append(math.log(max(eb, 1e-12) / max(ea, 1e-12)))
                ratio = f"{eb / ea:.3f}" if ea > 0 else "inf"
                worse += eb > 1.02 * ea
            t_logs.append(math.log(max(tb, 1e-6) / max(ta, 1e-6)))
            rows.append(f"| {name} | {ea:.4f} | {ia} | {ta:.2f} | {eb:.4f} | {ib} | {tb:.2f} | {ratio} |")
    print("| sequence | A E_RMS | A iterations | A s | B E_RMS | B iterations | B s | B/A E_RMS |")
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    gm = lambda logs: math.exp(sum(logs) / len(logs)) if logs else float("nan")
    print(f"\nB/A geometric mean: E_RMS {gm(e_logs):.4f} over {len(e_logs)} non-exact sequences, "
          f"time {gm(t_logs):.3f} over {len(t_logs)}; B more than 2% worse on {worse}.")


if __name__ == "__main__":
    main()
