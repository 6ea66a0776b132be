"""Network initialisation vs clustering initialisation on sequence folders.

Usage: python tools/network_eval.py RIGMO MODEL.safetensors SEQUENCE_DIR...
For each sequence: the solver from clustering (the default), from the network's bones, and
the network's bones with no refinement (--iterations 0: its top-4 Gaussian weights with
closed-form transforms). Prints a Markdown table from rigmo's own reports: E_RMS, solver
iterations and seconds, and Chamfer L1 in the unit cube of the first frame (the paper's
normalisation).
"""

import json
import os
import subprocess
import sys
import tempfile


def run(rigmo, seq, extra, tmp):
    meta = json.load(open(os.path.join(seq, "meta.json")))
    rep = os.path.join(tmp, "r.json")
    subprocess.run([rigmo, "convert", os.path.join(seq, "anim.pc2"), "--fps", str(meta.get("fps", 30)), "-q",
                    "-o", os.path.join(tmp, "x.glb"), "--report", rep] + extra, check=True, stdout=subprocess.DEVNULL)
    r = json.load(open(rep))
    return r["metrics"]["e_rms"], r["solver"]["iterations"], r["seconds"]["solve"], r["metrics"]["chamfer_l1"]


def main():
    rigmo, model, seqs = sys.argv[1], sys.argv[2], sys.argv[3:]
    net = ["--init", "network", "--model", model]
    print("| sequence | cluster E_RMS | iters | solve s | CD-L1 | network E_RMS | iters | solve s | CD-L1 | network bones only (--iterations 0) E_RMS | CD-L1 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for s in seqs:
            c = run(rigmo, s, [], tmp)
            n = run(rigmo, s, net, tmp)
            z = run(rigmo, s, net + ["--iterations", "0"], tmp)
            name = os.path.basename(os.path.normpath(s))
            print(f"| {name} | {c[0]:.4f} | {c[1]} | {c[2]:.2f} | {c[3]:.2e} | {n[0]:.4f} | {n[1]} | {n[2]:.2f} | {n[3]:.2e} | {z[0]:.3f} | {z[3]:.2e} |")


if __name__ == "__main__":
    main()
