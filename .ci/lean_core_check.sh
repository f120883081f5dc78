#!/usr/bin/env bash
# The lean core, as a user without torch gets it: build the wheel, install it (not editable) into a fresh venv
# without torch, and from another directory run the core CLI: help, the localizer list, a small pixel-nn and
# seqslam run, the leaderboard; a torch localizer and a torch command must fail in one line saying what to
# install (non-zero exit, no traceback). Needs a Python with hatchling (the [dev] extra) as `python`.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

fail() { echo "lean core check: FAILED: $*" >&2; exit 1; }

python -m pip wheel -q --no-deps --no-build-isolation -w "$tmp/wheel" "$root"
wheel=$(ls "$tmp"/wheel/placebench-*.whl)
python3 -m venv "$tmp/lean"
"$tmp/lean/bin/python" -m pip install -q "$wheel"
lean="$tmp/lean/bin"

mkdir "$tmp/elsewhere"
cd "$tmp/elsewhere"  # not the source tree: what runs is the installed wheel
"$lean/python" - <<'EOF' || fail "the lean venv is not what it should be"
import importlib.util, sys, sysconfig
import placebench
for mod in ("torch", "torchvision", "faiss"):
    assert importlib.util.find_spec(mod) is None, f"{mod} is installed in the lean venv: a core dependency pulls it"
site = sysconfig.get_paths()["purelib"]
assert placebench.__file__.startswith(site), f"placebench comes from {placebench.__file__}, not the wheel in {site}"
EOF

"$lean/placebench" --help >help.txt || fail "placebench --help exited $?"
grep -q " run " help.txt && grep -q " train " help.txt || fail "placebench --help does not list run and train"
"$lean/placebench" localizers list >list.txt || fail "placebench localizers list exited $?"
grep -E "^pixel-nn .* yes$" list.txt >/dev/null || fail "pixel-nn is not listed as available"$'\n'"$(cat list.txt)"
grep -E "^unified .* no: needs .*pip install 'placebench\[torch\]'" list.txt >/dev/null \
    || fail "unified is not listed as needing placebench[torch]"$'\n'"$(cat list.txt)"

for loc in pixel-nn seqslam; do
    "$lean/placebench" run "$loc" --out "runs/$loc" --env-arg num_frames=24 --no-progress >/dev/null \
        || fail "placebench run $loc exited $?"
done
"$lean/placebench" leaderboard runs --html site >board.txt || fail "placebench leaderboard exited $?"
grep -q "pixel-nn" board.txt && grep -q "seqslam" board.txt || fail "the leaderboard misses a run"$'\n'"$(cat board.txt)"
# the web page's template and assets are package data of the wheel
grep -q "pixel-nn" site/index.html && [ -s site/assets/leaderboard.js ] && [ -s site/assets/leaderboard.css ] \
    || fail "placebench leaderboard --html did not write the site from the installed wheel"

# hog/cohog need the classics extra; `placebench score` is core (a score matrix for the 24-frame route)
grep -E "^hog .* no: needs .*pip install 'placebench\[classics\]'" list.txt >/dev/null \
    || fail "hog is not listed as needing placebench[classics]"$'\n'"$(cat list.txt)"
"$lean/python" -c "import gymnasium, numpy as np, placebench
c = gymnasium.make('placebench/Synthetic-v0', num_frames=24).unwrapped
np.save('scores.npy', np.random.default_rng(0).random((c.n_queries, c.n_db)))" || fail "could not write a score matrix"
"$lean/placebench" score scores.npy --env-arg num_frames=24 --name scored --out runs/scored >/dev/null \
    || fail "placebench score exited $?"

# the scaffold's templates travel in the wheel (package data)
"$lean/placebench" new-localizer lean-check --dir scaffold >/dev/null || fail "placebench new-localizer exited $?"
for f in pyproject.toml README.md src/lean_check/__init__.py tests/test_lean_check.py; do
    [ -s "scaffold/lean-check/$f" ] || fail "placebench new-localizer did not write $f"
done

# without torch: one line naming what to install, a non-zero exit, no traceback
expect_install_line() {
    local rc=0
    "$lean/placebench" "$@" >out.txt 2>err.txt || rc=$?
    [ "$rc" -ne 0 ] || fail "placebench $* exited 0 without torch"
    ! grep -q "Traceback" err.txt out.txt || fail "placebench $* printed a traceback:"$'\n'"$(cat err.txt)"
    [ "$(wc -l <err.txt)" -eq 1 ] || fail "placebench $* did not fail in one line:"$'\n'"$(cat err.txt)"
    grep -q "needs .*torch.*: pip install 'placebench\[torch\]'" err.txt \
        || fail "placebench $* does not say to install placebench[torch]: $(cat err.txt)"
}
expect_install_line run unified --out runs/unified --env-arg num_frames=24
expect_install_line train scene --out train-out
[ ! -e runs/unified ] || fail "the failed run left runs/unified behind"
echo "lean core check: OK (wheel $(basename "$wheel") without torch: help, localizers list, run pixel-nn/seqslam, leaderboard (and its --html site), new-localizer; unified and train say to install placebench[torch])"
