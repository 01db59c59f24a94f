#!/usr/bin/env bash
# Mutation testing (issue 19 part 6; not part of CI): mutmut 3 over the modules a silent regression
# would hurt most, each with the tests that cover it; prints the kill rate per module.
#   bash tests/mutation.sh                      # every module below
#   bash tests/mutation.sh tacticli/rig/tsf.py  # one (or a few) of them
# Each module runs in its own scratch copy of the tracked files (MUTATION_DIR, default
# /tmp/tacticli-mutation/<module>), so a run never touches the checkout and can be resumed:
# mutmut remembers finished mutants. `cd <scratch> && mutmut results` / `mutmut show <name>` then
# list and explain the survivors. MUTATION_CHILDREN sets parallel mutants (default: CPU count).
set -euo pipefail

declare -A TESTS=(
  [tacticli/rig/tsf.py]="tests/rig/test_tsf.py tests/rig/test_tsf_accounting.py tests/rig/test_tsf_reference.py"
  [tacticli/recipes/cache.py]="tests/recipes/test_cache.py tests/recipes/test_recipes.py"
  [tacticli/explore.py]="tests/test_explore.py"
  [tacticli/evaluate.py]="tests/test_evaluate.py tests/test_evaluate_kfold.py"
  [tacticli/store/reader.py]="tests/store tests/rig/test_serial.py"
  [tacticli/beliefs/]="tests/test_beliefs.py tests/test_beliefs_calibration.py tests/test_beliefs_io.py tests/test_beliefs_selection.py tests/test_beliefs_units.py"
)
ORDER=(tacticli/rig/tsf.py tacticli/recipes/cache.py tacticli/explore.py tacticli/evaluate.py
       tacticli/store/reader.py tacticli/beliefs/)

root="$(cd "$(dirname "$0")/.." && pwd)"
work="${MUTATION_DIR:-/tmp/tacticli-mutation}"
children="${MUTATION_CHILDREN:-2}"
nice="${MUTATION_NICE:-15}"
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 TACTICLI_CACHE="$work/cache"
# the mutated copy must be the one imported: no worktree on the path
export PYTHONPATH=""
python -c "import mutmut" 2>/dev/null || { echo "mutmut missing: pip install -e '.[dev]'" >&2; exit 2; }

modules=("$@")
[ ${#modules[@]} -gt 0 ] || modules=("${ORDER[@]}")
summary=()
for module in "${modules[@]}"; do
  tests="${TESTS[$module]:-}"
  [ -n "$tests" ] || { echo "no tests configured for $module (known: ${ORDER[*]})" >&2; exit 2; }
  dir="$work/$(echo "${module%/}" | tr / _)"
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
    'pytest_add_cli_args = ["-p", "no:cacheprovider", "-q"]\n'
)
open(path, "w").write(text)
PY
  echo "== $module  (tests: $tests)"
  start=$SECONDS
  (cd "$dir" && nice -n "$nice" python -m mutmut run --max-children "$children" >"$dir/run.log" 2>&1) || {
    echo "mutmut failed on $module; see $dir/run.log" >&2; tail -20 "$dir/run.log" >&2; continue; }
  (cd "$dir" && python -m mutmut export-cicd-stats >/dev/null)
  line="$(python - "$dir/mutants/mutmut-cicd-stats.json" "$module" $((SECONDS - start)) <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
minutes = int(sys.argv[3]) / 60
tested = s["killed"] + s["survived"] + s["timeout"] + s["suspicious"] + s["segfault"]
killed = s["killed"] + s["timeout"] + s["segfault"]
rate = 100 * killed / tested if tested else float("nan")
print(f"{sys.argv[2]:28s} kill rate {rate:5.1f} %  ({killed} killed of {tested}; "
      f"{s['survived']} survived, {s['no_tests']} without a covering test, "
      f"{s['suspicious']} suspicious; {minutes:.0f} min)")
PY
)"
  echo "$line"; summary+=("$line")
  (cd "$dir" && python -m mutmut results 2>/dev/null | grep -E "survived|no tests" | head -50) || true
done
echo
echo "== kill rate per module"
printf '%s\n' "${summary[@]}"
