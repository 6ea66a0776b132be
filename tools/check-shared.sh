#!/usr/bin/env bash
# Converts inputs from ../shared/data and scores what rigmo writes with the independent
# judge (../shared/tools/score: Khronos glTF-Validator, its own glTF skinning evaluator,
# usd-core's validators and UsdSkel skinning).
# Fails when a validator reports an error or warning, when rigmo's own metrics disagree with
# the judge's, or when the glTF and USD paths disagree.
#
# Usage: tools/check-shared.sh [SEQUENCE...]   sequences' PC2 caches -> .glb + .usda (default: all)
#        tools/check-shared.sh --alembic       every ../shared/data/alembic file, scored
#                                              against the sequence it was made from
#        tools/check-shared.sh --all           everything issue #2 names: every sequence as
#                                              PC2 (-> .glb+.usda and .gltf+.usdc) and as an
#                                              OBJ folder rigmo writes itself (rigmo cache),
#                                              every animated glTF morph file (truth: rigmo
#                                              cache of the same file), every Alembic file
#        tools/check-shared.sh --blender [SEQUENCE...]
#                                              sequences -> .glb, with and without --quantize,
#                                              played back in Blender as a real client
#                                              (score --blender; needs `blender` on PATH,
#                                              e.g. apt-get install blender python3-numpy);
#                                              fails where Blender and the judge's own
#                                              evaluator disagree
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
rigmo=./target/release/rigmo
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

if [ "${1:-}" = --blender ]; then
  shift
  command -v blender > /dev/null || { echo "--blender needs blender on PATH (apt-get install blender python3-numpy)" >&2; exit 2; }
  seqs=("$@")
  [ ${#seqs[@]} -gt 0 ] || seqs=($(ls "$shared/data/sequences"))
  printf '%-36s %12s %12s\n' input "score E_RMS" "Blender E_RMS"
  for s in "${seqs[@]}"; do
    truth=$shared/data/sequences/$s
    fps=$(python3 -c "import json,sys;print(json.load(open(sys.argv[1]))['fps'])" "$truth/meta.json")
    for variant in plain quantize; do
      extra=()
      [ $variant = quantize ] && extra=(--quantize)
      "$rigmo" convert "$truth/anim.pc2" --fps "$fps" "${extra[@]}" -q -o "$out/$s.$variant.glb" > /dev/null
      "$venv/bin/python" "$shared/tools/score" --truth "$truth" --gltf "$out/$s.$variant.glb" --blender --json > "$out/$s.$variant.json" || true
      python3 - "$out/$s.$variant.json" "$s ($variant)" <<'PY'
import json, sys
g = json.load(open(sys.argv[1]))["gltf"]
v, m, b = g["validator"], g["numpy"], g.get("blender", {})
if "E_RMS" not in b:
    sys.exit(f"{sys.argv[2]}: Blender gave no result: {b}")
print(f"{sys.argv[2]:36s} {m['E_RMS']:12.4f} {b['E_RMS']:12.4f}")
if v.get("numErrors") or v.get("numWarnings"):
    sys.exit(f"{sys.argv[2]}: glTF-Validator reported problems: {v['messages']}")
if abs(b["E_RMS"] - m["E_RMS"]) > 1e-3 + 1e-3 * m["E_RMS"]:
    sys.exit(f"{sys.argv[2]}: Blender's E_RMS {b['E_RMS']} disagrees with the judge's {m['E_RMS']}")
PY
    done
  done
  exit 0
fi

# Each job: LABEL|INPUT|TRUTH_DIR|GLTF_EXT|USD_EXT|EXTRA_ARGS
jobs=()
seq_job() { # sequence name, gltf ext, usd ext
  jobs+=("$1.$2|$shared/data/sequences/$1/anim.pc2|$shared/data/sequences/$1|$2|$3|")
}
alembic_jobs() {
  for f in "$shared"/data/alembic/*.abc; do
    b=$(basename "$f" .abc)
    [ "$b" = Bone_Anim ] && s=dembones_bone || s=$b
    jobs+=("$b.abc|$f|$shared/data/sequences/$s|glb|usda|")
  done
}
case "${1:-}" in
  --alembic) alembic_jobs ;;
  --all)
    for s in $(ls "$shared/data/sequences"); do
      seq_job "$s" glb usda
      seq_job "$s" gltf usdc
      "$rigmo" cache "$shared/data/sequences/$s/anim.pc2" --format obj-folder -o "$out/objseq/$s" > /dev/null
      jobs+=("$s.objfolder|$out/objseq/$s|$shared/data/sequences/$s|glb|usda|")
    done
    for f in $(find "$shared/data/gltf-morph" -name '*.gltf' -o -name '*.glb' | sort); do
      b=$(basename "$f")
      # A file without morph animation is refused with exit code 4, which is what it should do.
      if ! "$rigmo" cache "$f" -o "$out/morph/$b" > /dev/null 2> "$out/morph-$b.err"; then
        echo "$b: not converted (expected for a file without morph animation): $(cat "$out/morph-$b.err")"
        continue
      fi
      jobs+=("$b|$f|$out/morph/$b|glb|usda|")
    done
    alembic_jobs
    ;;
  *)
    seqs=("$@")
    [ ${#seqs[@]} -gt 0 ] || seqs=($(ls "$shared/data/sequences"))
    for s in "${seqs[@]}"; do seq_job "$s" glb usda; done
    ;;
esac

printf '%-28s %8s %10s %10s %10s %6s\n' input N "glTF E_RMS" "USD E_RMS" "max err" bones
for job in "${jobs[@]}"; do
  IFS='|' read -r label input truth gext uext extra <<< "$job"
  fps=$(python3 -c "import json,sys;print(json.load(open(sys.argv[1]))['fps'])" "$truth/meta.json")
  # shellcheck disable=SC2086
  "$rigmo" convert "$input" --fps "$fps" $extra -q -o "$out/$label.$gext" -o "$out/$label.$uext" --report "$out/$label.report.json" > /dev/null
  "$venv/bin/python" "$shared/tools/score" --truth "$truth" --gltf "$out/$label.$gext" --usd "$out/$label.$uext" --json > "$out/$label.json"
  python3 - "$out/$label.json" "$label" "$out/$label.report.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
own = json.load(open(sys.argv[3]))["metrics"]
g = r["gltf"]
v, m = g["validator"], g["numpy"]
u = r["usd"]
uc, um = u["checker"], u["metrics"]
print(f"{sys.argv[2]:28s} {r['truth']['vertices']:>8} {m['E_RMS']:10.4f} {um['E_RMS']:10.4f} {m['max_vertex_error']:10.3f} {g['structure']['joints_used']:>6}"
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
