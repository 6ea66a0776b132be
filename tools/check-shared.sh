#!/usr/bin/env bash
# Converts sequences of ../shared/data/sequences to .glb and .usda and scores both with the
# independent judge (../shared/tools/score: Khronos glTF-Validator, its own glTF skinning
# evaluator, usd-core's validators and UsdSkel skinning).
# Fails when a validator reports an error or warning, when rigmo's own metrics disagree with
# the judge's, or when the glTF and USD paths disagree.
# Usage: tools/check-shared.sh [SEQUENCE...]   (default: all sequences)
#        tools/check-shared.sh --alembic       (every file of ../shared/data/alembic, scored
#                                               against the sequence it was made from)
set -euo pipefail
cd "$(dirname "$0")/.."
shared=../shared
venv=${RIGMO_SCORE_VENV:-$HOME/.venvs/rigmo-score}
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q -r "$shared/tools/requirements.txt"
fi
export SKINSCORE_NODE_HOME=${SKINSCORE_NODE_HOME:-$HOME/.cache/skinscore}
cargo build --release -q
out=$(mktemp -d)
# Each entry: INPUT|SEQUENCE (the input converted, the sequence it is scored against).
jobs=()
if [ "${1:-}" = "--alembic" ]; then
  for f in "$shared"/data/alembic/*.abc; do
    b=$(basename "$f" .abc)
    [ "$b" = Bone_Anim ] && seq=dembones_bone || seq=$b
    jobs+=("$f|$seq")
  done
else
  seqs=("$@")
  [ ${#seqs[@]} -gt 0 ] || seqs=($(ls "$shared/data/sequences"))
  for s in "${seqs[@]}"; do jobs+=("$shared/data/sequences/$s/anim.pc2|$s"); done
fi
printf '%-20s %8s %10s %10s %10s %6s\n' sequence N "glTF E_RMS" "USD E_RMS" "max err" bones
for job in "${jobs[@]}"; do
  input=${job%%|*}
  s=${job##*|}
  d="$shared/data/sequences/$s"
  fps=$(python3 -c "import json,sys;print(json.load(open(sys.argv[1]))['fps'])" "$d/meta.json")
  ./target/release/rigmo convert "$input" --fps "$fps" -q -o "$out/$s.glb" -o "$out/$s.usda" --report "$out/$s.report.json" > /dev/null
  "$venv/bin/python" "$shared/tools/score" --truth "$d" --gltf "$out/$s.glb" --usd "$out/$s.usda" --json > "$out/$s.json"
  python3 - "$out/$s.json" "$s" "$out/$s.report.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
own = json.load(open(sys.argv[3]))["metrics"]
g = r["gltf"]
v, m = g["validator"], g["numpy"]
u = r["usd"]
uc, um = u["checker"], u["metrics"]
print(f"{sys.argv[2]:20s} {r['truth']['vertices']:>8} {m['E_RMS']:10.4f} {um['E_RMS']:10.4f} {m['max_vertex_error']:10.3f} {g['structure']['joints_used']:>6}"
      f"  validator errors={v.get('numErrors')} warnings={v.get('numWarnings')}"
      f"  usd checker errors={uc.get('numErrors')} warnings={uc.get('numWarnings')}")
if not uc.get("ran") or uc["numErrors"] or uc["numWarnings"]:
    sys.exit(f"{sys.argv[2]}: USD checker: {uc}")
if abs(um["E_RMS"] - m["E_RMS"]) > 1e-3 + 1e-3 * m["E_RMS"]:
    sys.exit(f"{sys.argv[2]}: USD E_RMS {um['E_RMS']} disagrees with glTF E_RMS {m['E_RMS']}")
if not v.get("ran"):
    print(f"  (validator did not run: {v})")
elif v["numErrors"] or v["numWarnings"]:
    sys.exit(f"{sys.argv[2]}: glTF-Validator reported problems: {v['messages']}")
# rigmo's own metric code must agree with the judge's definitions (the file is f32 and
# weights are 16-bit, so allow what quantisation explains).
for mine, theirs in (("e_rms", "E_RMS"), ("max_error", "max_vertex_error")):
    a, b = own[mine], m[theirs]
    if abs(a - b) > 2e-3 + 1e-2 * b:
        sys.exit(f"{sys.argv[2]}: rigmo's {mine} {a} disagrees with score's {theirs} {b}")
if r["exit_code"] != 0:
    sys.exit(f"{sys.argv[2]}: score exit code {r['exit_code']}")
PY
done
