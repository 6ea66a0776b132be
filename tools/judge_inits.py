"""The RigMo network's rig and the solver's, scored by the independent judge.

Usage: python tools/judge_inits.py RIGMO MODEL.safetensors SCORE SEQUENCE_DIR...
SCORE is ../shared/tools/score run by a Python that has its requirements, for example
"/root/.venvs/score/bin/python ../shared/tools/score" (quote it as one argument).

For each sequence (a folder with mesh.obj, anim.pc2 and meta.json) four .glb files are
written and scored: the feed-forward rig (--init network-weights --iterations 0: the
network's bones and top-4 Gaussian weights, transforms in closed form), the solver from
the network (--init network), from clustering and the network competing (--init auto, the
default) and from clustering alone (--init cluster). Prints a
Markdown table of the judge's E_RMS and Chamfer L1 / L2 (its own evaluator, every frame)
and the glTF-Validator's error and warning counts summed over the four files.
"""

import json
import os
import shlex
import subprocess
import sys
import tempfile

MODES = [
    ("feed-forward", ["--init", "network-weights", "--iterations", "0"]),
    ("network", ["--init", "network"]),
    ("auto", ["--init", "auto"]),
    ("cluster", ["--init", "cluster"]),
]


def judge(score, seq, glb):
    out = subprocess.run(shlex.split(score) + ["--truth", seq, "--gltf", glb, "--json"], capture_output=True, text=True)
    r = json.loads(out.stdout)["gltf"]
    v = r["validator"]
    return r["numpy"], v.get("numErrors", 0) + v.get("numWarnings", 0)


def main():
    rigmo, model, score, seqs = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
    head = " | ".join(f"{m} E_RMS | CD-L1 | CD-L2" for m, _ in MODES)
    print(f"| sequence | {head} | validator errors + warnings |")
    print("|---" * (1 + 3 * len(MODES) + 1) + "|")
    with tempfile.TemporaryDirectory() as tmp:
        for s in seqs:
            meta = json.load(open(os.path.join(s, "meta.json")))
            cells, problems = [], 0
            for name, extra in MODES:
                glb = os.path.join(tmp, f"{name}.glb")
                if name != "cluster":
                    extra = extra + ["--model", model]
                subprocess.run([rigmo, "convert", os.path.join(s, "anim.pc2"), "--fps", str(meta.get("fps", 30)), "-q", "-o", glb] + extra,
                               check=True, stdout=subprocess.DEVNULL)
                m, p = judge(score, s, glb)
                problems += p
                cells.append(f"{m['E_RMS']:.4f} | {m['CD_L1']:.2e} | {m['CD_L2']:.2e}")
            print(f"| {os.path.basename(os.path.normpath(s))} | {' | '.join(cells)} | {problems} |")


if __name__ == "__main__":
    main()
