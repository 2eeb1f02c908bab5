#!/usr/bin/env bash
# Install what multiscale needs on Debian bookworm, and nothing that is already there.
# Idempotent: a second run checks and exits in about a second.
# Runs as root (or with sudo); never touches Debian's numpy.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY=/usr/bin/python3

packages=(
  python3-dolfinx python3-petsc4py python3-mpi4py liggghts python3-numba python3-gmsh
  python3-networkx python3-pytest python3-scipy python3-matplotlib python3-tqdm
  python3-skimage openmpi-bin make
)

missing=()
for p in "${packages[@]}"; do
  status="$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)"
  [[ "$status" == "install ok installed" ]] || missing+=("$p")
done

if ((${#missing[@]})); then
  echo "install.sh: installing ${missing[*]}"
  sudo=""
  [[ "$(id -u)" == 0 ]] || sudo="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get update -q
  $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

# Make `import multiscale` work for the system Python from this checkout: a .pth file in
# the site directory Debian's python3 reads for local packages (no pip, numpy untouched).
site="$($PY -c 'import sysconfig; print(sysconfig.get_path("purelib", "posix_local"))' 2>/dev/null || true)"
[[ -n "$site" ]] || site="/usr/local/lib/python3/dist-packages"
pth="$site/multiscale-checkout.pth"
if [[ "$(cat "$pth" 2>/dev/null || true)" != "$here" ]]; then
  sudo=""
  [[ -w "$(dirname "$site")" || "$(id -u)" == 0 ]] || sudo="sudo"
  $sudo mkdir -p "$site"
  echo "$here" | $sudo tee "$pth" >/dev/null
  echo "install.sh: $PY now imports multiscale from $here ($pth)"
fi

# a Debian numpy is what dolfinx was built against
(cd / && $PY -c 'import numpy, multiscale, sys; v = numpy.__version__
sys.exit(0 if v.startswith("1.24") else f"numpy {v} is not Debian'"'"'s 1.24: a pip install replaced it; remove it (pip uninstall numpy) or dolfinx breaks")')
