"""Issue 19's "Must show": the mutations its Why section names are each killed by the default
test selection (not part of CI; run by hand, it takes a few minutes):

    python tests/mutation_why.py            # every mutation
    python tests/mutation_why.py resync     # one of them

Each mutation is applied to a scratch copy of the checkout's tracked files; the tests that
cover it run there and must fail. A mutation whose code is gone (the module was rewritten)
is reported as such: update its text here.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# name: (file, code, mutated code, the tests to run)
MUTATIONS = {
    "resync": (  # _FileScan._resync disabled: junk between chunks loses the rest of the file
        "tacticli/store/reader.py",
        "        buf, n = self.buf, len(self.buf)\n        lo = off + 1\n",
        "        buf, n = self.buf, len(self.buf)\n        return n\n        lo = off + 1\n",
        ["tests/store/"],
    ),
    "frame_counts": (  # _Assembler._close ignores the end record's frame counts
        "tacticli/store/reader.py",
        "intact = end is not None and got == {k: v for k, v in expected.items() if v}",
        "intact = end is not None",
        ["tests/store/"],
    ),
    "key_version": (  # recipes' step_key ignores the tacticli version
        "tacticli/recipes/cache.py",
        '"v": tacticli.__version__,',
        '"v": "0",',
        ["tests/recipes/"],
    ),
    "key_inputs": (  # step_key ignores input-file fingerprints (keys the path only)
        "tacticli/recipes/cache.py",
        'seen.append(("file", fingerprint(p)))',
        'seen.append(("file", str(p)))',
        ["tests/recipes/"],
    ),
    "accuracy_zeros": (  # viz.replay.accuracy_matrix pads short runs with zeros, not NaN
        "tacticli/viz/replay.py",
        "out = np.full((len(runs), T), np.nan)",
        "out = np.zeros((len(runs), T))",
        ["tests/viz/test_replay.py"],
    ),
    "pca_scaler": (  # PCA's min-max scaler refitted on the data being transformed
        "tacticli/encode/base.py",
        "            blocks[p] = m.apply(X)\n",
        "            blocks[p] = m.apply(X)\n"
        "            if 'data_min' in m.info:\n"
        "                from tacticli.encode.pca import min_max_scaling\n"
        "                lo_hi = np.array([m.info['data_min'], m.info['data_max']])\n"
        "                s_tr, o_tr = min_max_scaling(lo_hi)\n"
        "                s_te, o_te = min_max_scaling(X)\n"
        "                ct = m.matrix / s_tr[:, None]\n"
        "                blocks[p] = (X * s_te + o_te) @ ct + m.bias - o_tr @ ct\n",
        ["tests/encode/test_pca.py"],
    ),
}


def main(names: list[str]) -> int:
    unknown = set(names) - set(MUTATIONS)
    if unknown:
        print(f"unknown mutation(s) {sorted(unknown)}; known: {', '.join(MUTATIONS)}")
        return 2
    scratch = Path(tempfile.mkdtemp(prefix="tacticli-why-"))
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT, capture_output=True, check=True,
    ).stdout.split(b"\0")  # fmt: skip
    for f in filter(None, files):
        src = ROOT / os.fsdecode(f)
        if src.is_file():
            (scratch / os.fsdecode(f)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, scratch / os.fsdecode(f))
    env = {**os.environ, "PYTHONPATH": str(scratch), "OPENBLAS_NUM_THREADS": "1",
           "OMP_NUM_THREADS": "1", "TACTICLI_CACHE": str(scratch / ".cache")}  # fmt: skip
    env.setdefault("TACTICLI_SHARED", str(ROOT.parent / "shared"))
    survived = 0
    try:
        for name in names or MUTATIONS:
            rel, old, new, tests = MUTATIONS[name]
            path = scratch / rel
            text = path.read_text()
            if text.count(old) != 1:
                print(f"{name}: the code to mutate is not in {rel} (rewritten?): update it here")
                survived += 1
                continue
            path.write_text(text.replace(old, new))
            try:
                run = subprocess.run(
                    [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests],
                    cwd=scratch,
                    env=env,
                    capture_output=True,
                    text=True,
                )
            finally:
                path.write_text(text)
            failed = [ln.split(" - ")[0] for ln in run.stdout.splitlines()
                      if ln.startswith("FAILED")]  # fmt: skip
            if run.returncode == 1 and failed:
                print(f"{name}: killed by")
                print("".join(f"    {f[len('FAILED ') :]}\n" for f in failed), end="")
            else:
                survived += 1
                print(f"{name}: SURVIVED (pytest exit {run.returncode})")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return int(survived > 0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
