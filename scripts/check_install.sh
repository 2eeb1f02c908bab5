#!/usr/bin/env bash
# A regular (non-editable) pip install works away from the checkout: a scratch venv over the system
# site packages (Debian's numpy, dolfinx, numba), `pip install --no-deps --no-build-isolation` of a
# copy of the checkout, then from another folder `multiscale --version`, `multiscale scenes` and
# `multiscale run tiny --stages dem` (the decks and the shipped scene come from the installed
# package). About 20 s of DEM on a free core. Run by .ci/run; `make check-install` runs it by hand.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
scratch="$(mktemp -d "${TMPDIR:-/tmp}/multiscale-install.XXXXXX")"
trap 'rm -rf "$scratch"' EXIT
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_btl_base_warn_component_unused=0
unset PYTHONPATH

# a copy, so that the build's build/ and *.egg-info do not land in the checkout
mkdir "$scratch/src"
tar -C "$repo" --exclude=./runs --exclude=./.git --exclude=./build --exclude='*.egg-info' \
    --exclude=__pycache__ -cf - . | tar -C "$scratch/src" -xf -
/usr/bin/python3 -m venv --system-site-packages "$scratch/venv"
"$scratch/venv/bin/python" -m pip install -q --no-deps --no-build-isolation --root-user-action=ignore "$scratch/src"
rm -rf "$scratch/src"

mkdir "$scratch/elsewhere"
cd "$scratch/elsewhere"
where="$("$scratch/venv/bin/python" -c 'import multiscale; print(multiscale.__file__)')"
[[ "$where" == "$scratch/venv/"* ]] || { echo "check_install: multiscale imported from $where, not the venv" >&2; exit 1; }
"$scratch/venv/bin/multiscale" --version
"$scratch/venv/bin/multiscale" scenes | grep -q '^tiny ' || { echo "check_install: 'multiscale scenes' lists no tiny" >&2; exit 1; }
"$scratch/venv/bin/multiscale" run tiny --stages dem --out "$scratch/tiny"
for f in manifest.json dem/summary.json dem/particles.pvd dem/snap_12/particles.vtp dem/snap_12/contacts.vtp; do
  [[ -f "$scratch/tiny/$f" ]] || { echo "check_install: $scratch/tiny/$f is missing" >&2; exit 1; }
done
echo "check_install: a regular install runs tiny's DEM from $scratch/elsewhere"
