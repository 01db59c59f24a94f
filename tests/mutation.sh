#!/usr/bin/env bash
# Mutation testing (issue 19 part 6; not part of CI): mutmut 3 over the modules a silent regression
# would hurt most, each with the fast tests that cover it; prints the kill rate per module.
#   bash tests/mutation.sh                      # every module below
#   bash tests/mutation.sh tacticli/rig/tsf.py  # one (or a few) of them
#   MUTATION_SAMPLE=60 MUTATION_SEED=19 bash tests/mutation.sh tacticli/beliefs/   # a sample
#   MUTATION_SURVIVORS=1 bash tests/mutation.sh tacticli/explore.py  # after adding tests
# Each module runs in its own scratch copy of the tracked files (MUTATION_DIR, default
# /tmp/tacticli-mutation/<module>), so a run never touches the checkout and can be resumed:
# mutmut remembers finished mutants (MUTATION_FRESH=1 starts over: do that after the module changes,
# mutmut 3.10 can leave stale mutant files behind otherwise). `cd <scratch> && mutmut
# results` / `mutmut show <name>` list and explain the survivors. Runs are niced (MUTATION_NICE,
# default 15) with MUTATION_CHILDREN parallel mutants (default 2). A survivor that no test can
# kill goes into tests/mutation_equivalent.txt with the reason; it is left out of the rate.
# Mutants per module (2026-12-15, evening): tsf.py 1203, the recipe cache key 84 (of cache.py's
# 435), explore.py ~1890, evaluate.py ~900, store/reader.py 1907, store/fastdecode.py 534,
# beliefs/ ~4490. A sample of 80 reader mutants took 9-21 min, 100 of tsf.py 6 min (load 10-35). On an idle 2-core
# machine a mutant takes ~1-3 s (killed) to ~10-30 s (survivor, every covering test runs): the key
# ~5 min, tsf.py ~30 min, explore/evaluate/reader/beliefs 1-3 h each, so sample those. On the
# shared machine of 2026-12-15 (load 20-50, niced) 60 mutants took 30-60 min.
set -euo pipefail

declare -A TESTS=(
  [tacticli/rig/tsf.py]="tests/rig/test_tsf.py tests/rig/test_tsf_accounting.py tests/rig/test_tsf_reference.py tests/rig/test_tsf_sp.py tests/rig/test_tsf_edges.py"
  [tacticli/recipes/cache.py]="tests/recipes/test_cache_key.py tests/recipes/test_cache.py"
  [tacticli/explore.py]="tests/test_explore.py tests/test_explore_edges.py tests/test_infogain_mixed.py"
  [tacticli/evaluate.py]="tests/test_evaluate.py tests/test_evaluate_kfold.py tests/test_evaluate_edges.py --deselect tests/test_evaluate.py::test_real_scimeca_pca_inside_each_split"
  [tacticli/store/reader.py]="tests/store/test_report.py tests/store/test_recovery.py tests/store/test_roundtrip.py tests/store/test_bulk.py tests/store/test_chunk_frames.py tests/store/test_partial_channels.py tests/store/test_proto_files.py tests/store/test_cli_store.py tests/store/test_fastdecode.py tests/store/test_reader_reference.py tests/store/test_fastdecode_layouts.py"
  [tacticli/store/fastdecode.py]="tests/store/test_fastdecode.py tests/store/test_fastdecode_layouts.py tests/store/test_reader_reference.py tests/store/test_roundtrip.py tests/store/test_partial_channels.py"
  [tacticli/beliefs/]="tests/test_beliefs.py tests/test_beliefs_edges.py tests/test_beliefs_batched.py tests/test_fit_speed.py tests/test_beliefs_calibration.py tests/test_beliefs_io.py tests/test_beliefs_selection.py tests/test_beliefs_units.py"
)
ORDER=(tacticli/rig/tsf.py tacticli/recipes/cache.py tacticli/explore.py tacticli/evaluate.py
       tacticli/store/reader.py tacticli/store/fastdecode.py tacticli/beliefs/)
# only these mutants of a module (fnmatch patterns on mutmut's names): of recipes/cache.py the key
declare -A ONLY=(
  [tacticli/recipes/cache.py]="tacticli.recipes.cache.x_file_digest__* tacticli.recipes.cache.x_fingerprint__* tacticli.recipes.cache.x__inputs__* tacticli.recipes.cache.x_step_key__*"
)
# MUTATION_SAMPLE=N runs a random sample of N mutants per module (seed MUTATION_SEED, default 0)
# and reports its kill rate with a 95 % Wilson interval; MUTATION_FRESH=1 starts from scratch.

root="$(cd "$(dirname "$0")/.." && pwd)"
work="${MUTATION_DIR:-/tmp/tacticli-mutation}"
children="${MUTATION_CHILDREN:-2}"
nice="${MUTATION_NICE:-15}"
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 TACTICLI_CACHE="$work/cache"
# the scratch copies sit outside the checkout: the real datasets are found beside the checkout
export TACTICLI_SHARED="${TACTICLI_SHARED:-$(cd "$(dirname "$0")/../.." && pwd)/shared}"
# the mutated copy must be the one imported: no worktree on the path
export PYTHONPATH=""
python -c "import mutmut" 2>/dev/null || { echo "mutmut missing: pip install -e '.[dev]'" >&2; exit 2; }

modules=("$@")
[ ${#modules[@]} -gt 0 ] || modules=("${ORDER[@]}")
summary=()
failed=0
for module in "${modules[@]}"; do
  tests="${TESTS[$module]:-}"
  [ -n "$tests" ] || { echo "no tests configured for $module (known: ${ORDER[*]})" >&2; exit 2; }
  dir="$work/$(echo "${module%/}" | tr / _)"
  [ "${MUTATION_FRESH:-0}" = 1 ] && rm -rf "$dir"
  mkdir -p "$dir"
  # tracked files as they are in the checkout now (edits included), never data or outputs
  (cd "$root" && git ls-files -z --cached --others --exclude-standard | \
     xargs -0 cp --parents -u -t "$dir" 2>/dev/null || true)
  pattern="$module"
  [[ "$module" == */ ]] && pattern="${module}*"
  # this module's [tool.mutmut] replaces the repository's default one in the scratch copy
  python - "$dir/pyproject.toml" "$pattern" $tests <<'PY'
import re, sys, json
path, pattern, *tests = sys.argv[1:]
text = open(path).read()
text = re.sub(r"(?ms)^\[tool\.mutmut\]\n.*?(?=^\[|\Z)", "", text)
text += (
    "\n[tool.mutmut]\n"
    'source_paths = ["tacticli/"]\n'
    # tests read shipped recipes, datasets' manifests and docs relative to the checkout
    'also_copy = ["recipes/", "datasets/", "docs/", "examples/", "README.md"]\n'
    f"only_mutate = {json.dumps([pattern])}\n"
    f"pytest_add_cli_args_test_selection = {json.dumps(tests)}\n"
    'pytest_add_cli_args = ["-p", "no:cacheprovider", "-p", "tests.mutation_ids", "-q"]\n'
)
open(path, "w").write(text)
PY
  echo "== $module  (tests: $tests)"
  set -f; only=(${ONLY[$module]:-}); set +f
  start=$SECONDS
  names=("${only[@]}")
  if [ -n "${MUTATION_SAMPLE:-}" ] && [ ! -s "$dir/sample.txt" ]; then
    # generate the mutants and the test map (nothing matches the name, so nothing runs), then draw
    (cd "$dir" && nice -n "$nice" python -m mutmut run --max-children "$children" \
       "no-such-mutant" >"$dir/generate.log" 2>&1) || true
    python - "$dir/mutants" "${MUTATION_SAMPLE}" "${MUTATION_SEED:-0}" "${only[@]}" \
      >"$dir/sample.txt" <<'PY'
import fnmatch, json, pathlib, random, sys
root, n, seed, *patterns = sys.argv[1:]
keys = sorted(
    k for meta in pathlib.Path(root).rglob("*.meta")
    for k in json.loads(meta.read_text())["exit_code_by_key"]
    if not patterns or any(fnmatch.fnmatch(k, p) for p in patterns)
)
print("\n".join(sorted(random.Random(int(seed)).sample(keys, min(int(n), len(keys))))))
PY
  fi
  [ -s "$dir/sample.txt" ] && mapfile -t names <"$dir/sample.txt"
  run=("${names[@]}")
  if [ "${MUTATION_SURVIVORS:-0}" = 1 ] && [ -s "$dir/results.txt" ]; then
    # only what survived last time (after adding tests). A changed test selection makes mutmut
    # forget every verdict, so the earlier ones are kept aside and merged back below: a mutant
    # killed before stays killed, as tests were only added.
    cp "$dir/results.txt" "$dir/results.before.txt"
    mapfile -t run < <(python - "$dir/results.txt" "${names[@]}" <<'PY'
import fnmatch, sys
path, *names = sys.argv[1:]
for row in open(path):
    name, _, verdict = row.strip().rpartition(": ")
    if verdict in ("survived", "suspicious", "no tests") and (
        not names or any(fnmatch.fnmatch(name, p) for p in names)
    ):
        print(name)
PY
)
  fi
  if [ ${#run[@]} -gt 0 ] || [ "${MUTATION_SURVIVORS:-0}" != 1 ]; then
    (cd "$dir" && nice -n "$nice" python -m mutmut run --max-children "$children" "${run[@]}" \
       >"$dir/run.log" 2>&1) || {
      echo "mutmut failed on $module; see $dir/run.log" >&2; tail -20 "$dir/run.log" >&2
      summary+=("$module  FAILED (see $dir/run.log)"); failed=1; continue; }
  fi
  (cd "$dir" && python -m mutmut results --all true >"$dir/results.txt" 2>/dev/null) || true
  if [ "${MUTATION_SURVIVORS:-0}" = 1 ] && [ -s "$dir/results.before.txt" ]; then
    python - "$dir/results.before.txt" "$dir/results.txt" <<'PY'
import sys
before, now = sys.argv[1:]
def read(path):
    out = {}
    for row in open(path):
        name, sep, verdict = row.strip().rpartition(": ")
        if sep:
            out[name] = verdict
    return out
merged = read(before)
merged.update({k: v for k, v in read(now).items() if v != "not checked"})
open(now, "w").write("".join(f"{k}: {v}\n" for k, v in merged.items()))
PY
    rm "$dir/results.before.txt"
  fi
  line="$(python - "$dir/results.txt" "$module" $((SECONDS - start)) "$root/tests/mutation_equivalent.txt" \
           "${MUTATION_SAMPLE:-}" "${names[@]}" <<'PY'
import collections, fnmatch, math, sys
path, module, seconds, equivalent_file, sample, *names = sys.argv[1:]
equivalent = {}
for row in open(equivalent_file):
    if row.strip() and not row.startswith("#"):
        name, _, why = row.strip().partition(" ")
        equivalent[name] = why.strip()
status = {}
for row in open(path):
    name, sep, verdict = row.strip().rpartition(": ")
    if sep and (not names or any(fnmatch.fnmatch(name, p) for p in names)):
        status[name] = "equivalent" if verdict == "survived" and name in equivalent else verdict
c = collections.Counter(status.values())
killed = c["killed"] + c["timeout"] + c["segfault"]
tested = killed + c["survived"] + c["suspicious"]
rate = killed / tested if tested else float("nan")
ci = ""
if sample and tested:  # Wilson interval of the sampled kill rate
    z = 1.96
    centre = (rate + z * z / (2 * tested)) / (1 + z * z / tested)
    half = z * math.sqrt(rate * (1 - rate) / tested + z * z / (4 * tested**2)) / (1 + z * z / tested)
    ci = f" [sample; 95 % CI {100 * (centre - half):.1f}-{100 * (centre + half):.1f}]"
print(f"{module:28s} kill rate {100 * rate:5.1f} %{ci}  ({killed} killed of {tested} non-equivalent; "
      f"{c['timeout']} by timeout, {c['survived']} survived, {c['suspicious']} suspicious; "
      f"{c['equivalent']} equivalent, {c['no tests']} without a covering test; "
      f"{int(seconds) / 60:.0f} min)")
PY
)"
  echo "$line"; summary+=("$line")
  grep -E ": (survived|no tests|suspicious)$" "$dir/results.txt" | head -80 || true
done
echo
echo "== kill rate per module"
printf '%s\n' "${summary[@]}"
exit "$failed"
