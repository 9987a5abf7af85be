#!/usr/bin/env bash
# Make `uv` available without touching the system Python (PEP 668 systems such as Debian 12+ and
# Ubuntu 23.04+ refuse `pip install --user`). In order:
#   1. a `uv` already on PATH (or in this project's bootstrap directory) is used as it is;
#   2. else `pipx install uv` when pipx is there (uv lands in pipx's bin directory);
#   3. else a private virtual environment, `python3 -m venv`, in $REACHASSIST_BOOTSTRAP_DIR
#      (default: .bootstrap/ in the project), and `pip install uv` into it; .bootstrap/bin/uv
#      links to it (the Makefile and scripts/test.sh put .bootstrap/bin on PATH: only uv, not
#      that environment's python, so uv's own interpreter discovery is unchanged).
# When neither pipx nor a working venv+pip exists, it stops naming the package to install.
# Says in one line what it did. Prints nothing else on success.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
dir="${REACHASSIST_BOOTSTRAP_DIR:-$root/.bootstrap}"
export PATH="$dir/bin:$PATH"
python="${PYTHON:-python3}"

if command -v uv >/dev/null 2>&1; then
  echo "uv: using $(command -v uv) ($(uv --version))"
  exit 0
fi

if command -v pipx >/dev/null 2>&1; then
  pipx install --quiet uv >/dev/null
  pipx_bin="$(pipx environment --value PIPX_BIN_DIR 2>/dev/null || echo "$HOME/.local/bin")"
  mkdir -p "$dir/bin"
  ln -sf "$pipx_bin/uv" "$dir/bin/uv"
  echo "uv: installed with pipx into $pipx_bin ($("$dir/bin/uv" --version))"
  exit 0
fi

if ! command -v "$python" >/dev/null 2>&1; then
  echo "uv: not found, and no $python to install it with: install python3 and python3-venv" \
    "(Debian/Ubuntu: apt-get install python3-venv), or pipx, or uv itself" >&2
  exit 1
fi

venv="$dir/venv"
mkdir -p "$dir"
rm -rf "$venv"
if ! "$python" -m venv "$venv" >/dev/null 2>"$dir/venv.log" || [ ! -x "$venv/bin/pip" ]; then
  rm -rf "$venv"
  echo "uv: not found, and $python cannot create a virtual environment with pip ($(tail -n 1 "$dir/venv.log" 2>/dev/null)):" \
    "install python3-venv (Debian/Ubuntu: apt-get install python3-venv) or pipx" >&2
  exit 1
fi
rm -f "$dir/venv.log"
if ! "$venv/bin/pip" install --quiet --disable-pip-version-check uv; then
  echo "uv: pip could not install uv from the package index into $venv" >&2
  exit 1
fi
mkdir -p "$dir/bin"
ln -sf ../venv/bin/uv "$dir/bin/uv"
echo "uv: installed into a private environment $venv ($("$dir/bin/uv" --version))"
