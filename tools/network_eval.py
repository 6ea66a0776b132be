"""Network initialisation vs clustering initialisation on sequence folders.

Usage: python tools/network_eval.py RIGMO MODEL.safetensors SEQUENCE_DIR...
For each sequence: the solver from clustering alone (--init cluster), from clustering and
the network's partition competing (--init auto, the default), from the network's bones as
a partition that clustering refines (--init network), from the network's weights
(--init network-weights), and the network's rig with no refinement (network-weights with
--iterations 0: its top-4 Gaussian weights with closed-form transforms). Prints two
Markdown tables from rigmo's own reports.

1. Final figures: E_RMS, solver iterations and seconds, and Chamfer L1 in the unit cube of
   the first frame (the paper's normalisation).
2. Time to the same error, clustering vs --init network: the target is the worse of the
   two final E_RMS (both runs reach it). Each run's E_RMS history gives the iterations it needs to get there, and the solve
   is re-run with exactly that many iterations to time it (initialisation included). The
   ratio is cluster seconds / network seconds: above 1, the network start is faster.
   This table's runs all have --rest-iterations 0 --scale-iterations 0: the history is the
   alternation's, and the bind-pose and stretch rounds that follow it (the same for either
   start) would lower the final E_RMS below anything the history holds, so that both runs
   would be timed at their whole bound.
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
    return json.load(open(rep))


def summary(r):
    return r["metrics"]["e_rms"], r["solver"]["iterations"], r["seconds"]["solve"], r["metrics"]["chamfer_l1"]


def iterations_to(history, target):
    """First iteration whose E_RMS is at most `target` (0 = the initialisation itself)."""
    for i, e in enumerate(history):
        if e <= target:
            return i
    return len(history) - 1


def main():
    rigmo, model, seqs = sys.argv[1], sys.argv[2], sys.argv[3:]
    net = ["--init", "network", "--model", model]
    auto = ["--init", "auto", "--model", model]
    clu = ["--init", "cluster"]
    netw = ["--init", "network-weights", "--model", model]
    final = []
    same = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in seqs:
            name = os.path.basename(os.path.normpath(s))
            rc, rn = run(rigmo, s, clu, tmp), run(rigmo, s, net, tmp)
            c, n = summary(rc), summary(rn)
            a = summary(run(rigmo, s, auto, tmp))
            w = summary(run(rigmo, s, netw, tmp))
            z = summary(run(rigmo, s, netw + ["--iterations", "0"], tmp))
            final.append(f"| {name} | {c[0]:.4f} | {c[2]:.2f} | {c[3]:.2e} | {a[0]:.4f} | {a[2]:.2f} | {n[0]:.4f} | {n[2]:.2f} | {n[3]:.2e} "
                         f"| {w[0]:.4f} | {w[2]:.2f} | {z[0]:.3f} | {z[3]:.2e} |")
            # Without the bind-pose and stretch rounds, so that the history ends at the final error.
            no_rounds = ["--rest-iterations", "0", "--scale-iterations", "0"]
            hc, hn = run(rigmo, s, clu + no_rounds, tmp), run(rigmo, s, net + no_rounds, tmp)
            # The reports round nothing, so the comparison is on the same numbers rigmo printed.
            target = max(hc["metrics"]["e_rms"], hn["metrics"]["e_rms"])
            ic = iterations_to(hc["solver"]["e_rms_history"], target)
            inn = iterations_to(hn["solver"]["e_rms_history"], target)
            tc = summary(run(rigmo, s, clu + no_rounds + ["--iterations", str(ic)], tmp))[2]
            tn = summary(run(rigmo, s, net + no_rounds + ["--iterations", str(inn)], tmp))[2]
            same.append(f"| {name} | {target:.4f} | {ic} | {tc:.2f} | {inn} | {tn:.2f} | {tc / max(tn, 1e-9):.2f} |")
    print("| sequence | cluster E_RMS | solve s | CD-L1 | auto E_RMS | solve s | network E_RMS | solve s | CD-L1 "
          "| network-weights E_RMS | solve s | feed-forward (network-weights, 0 iterations) E_RMS | CD-L1 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(final))
    print()
    print("| sequence | target E_RMS | cluster iters | cluster s | network iters | network s | cluster s / network s |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(same))


if __name__ == "__main__":
    main()
