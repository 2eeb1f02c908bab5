#!/usr/bin/env bash
# Install what multiscale needs on Debian bookworm, and nothing that is already there:
#   1. the Debian packages (apt-get, only those missing);
#   2. this checkout into the system Python with pip, editable, without dependencies and without
#      build isolation:
#        pip install --break-system-packages --no-deps --no-build-isolation -e .
#      --no-deps: pip installs nothing else, so Debian's numpy (which dolfinx was built against)
#      stays; --no-build-isolation: the build uses Debian's setuptools, no download; -e: the
#      checkout is what runs (an edit needs no reinstall, `make test` tests the checkout);
#      --break-system-packages: Debian's pip refuses the system Python otherwise (PEP 668) -- safe
#      here because nothing but multiscale itself is installed, into /usr/local. The result is an
#      ordinary pip install: `multiscale` on PATH, `pip show multiscale`, `pip uninstall multiscale`.
# Idempotent: a second run checks and exits in about a second. Runs as root (or with sudo).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY=/usr/bin/python3

packages=(
  python3-dolfinx python3-petsc4py python3-mpi4py liggghts libliggghts3 python3-numba python3-gmsh
  python3-networkx python3-pytest python3-scipy python3-matplotlib python3-tqdm
  python3-skimage openmpi-bin make
  python3-dolfinx-mpc python3-pytest-mpi python3-pytest-xdist python3-tifffile python3-pil python3-pip python3-venv
  python3-vtk9 python3-jsonschema
)

sudo=""
[[ "$(id -u)" == 0 ]] || sudo="sudo"

missing=()
for p in "${packages[@]}"; do
  status="$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)"
  [[ "$status" == "install ok installed" ]] || missing+=("$p")
done

if ((${#missing[@]})); then
  echo "install.sh: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get update -q
  $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

# an older install.sh put the checkout on every Python's path through this file: remove it
site="$($PY -c 'import sysconfig; print(sysconfig.get_path("purelib", "posix_local"))' 2>/dev/null || true)"
for old in "$site/multiscale-checkout.pth" /usr/local/lib/python3*/dist-packages/multiscale-checkout.pth; do
  if [[ -f "$old" ]]; then
    $sudo rm -f "$old"
    echo "install.sh: removed $old (left by an older install.sh)"
  fi
done

# installed already, editable, from this checkout, at this version: nothing to do
version="$(sed -n 's/^__version__ = "\(.*\)"$/\1/p' "$here/multiscale/__init__.py")"
check='import json, sys
from importlib import metadata
here, version = sys.argv[1], sys.argv[2]
dist = metadata.distribution("multiscale")
url = json.loads(dist.read_text("direct_url.json") or "{}")
ok = (dist.version == version and url.get("url") == "file://" + here
      and url.get("dir_info", {}).get("editable") and dist.read_text("entry_points.txt"))
print("yes" if ok else "no")'
installed="$(cd / && $PY -c "$check" "$here" "$version" 2>/dev/null || true)"
if [[ "$installed" != "yes" ]]; then
  echo "install.sh: pip install --no-deps --no-build-isolation -e $here (system Python, numpy untouched)"
  (cd "$here" && $sudo $PY -m pip install -q --break-system-packages --no-deps --no-build-isolation \
      --root-user-action=ignore --no-warn-script-location -e "$here")
fi

# a Debian numpy is what dolfinx was built against
(cd / && $PY -c 'import numpy, multiscale, sys; v = numpy.__version__
sys.exit(0 if v.startswith("1.24") else f"numpy {v} is not Debian'"'"'s 1.24: a pip install replaced it; remove it (pip uninstall numpy) or dolfinx breaks")')
