#!/usr/bin/env bash
# Create the benchmark-only environment holding pyHarm (PyPI "pyHarm-os") for the peer
# comparison of benchmarks/bench_peer.py. pyHarm is NEVER a geardyn dependency: it lives
# only in benchmarks/.venv-pyharm (gitignored through "benchmarks/.venv*/").
#
# Usage:  bash benchmarks/setup_pyharm_env.sh            # default interpreter
#         PYHARM_PYTHON=/path/to/python3.12 bash benchmarks/setup_pyharm_env.sh
#
# pyHarm-os 1.2.2 requires Python >= 3.11, jax < 0.6, numba 0.62-0.68, numpy < 2.5,
# scipy >= 1.15.2 (see its wheel metadata); pip resolves a consistent set from those pins.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="${PYHARM_VENV:-$here/.venv-pyharm}"
version="${PYHARM_VERSION:-1.2.2}"

pick_python() {
    if [[ -n "${PYHARM_PYTHON:-}" ]]; then echo "$PYHARM_PYTHON"; return; fi
    for cand in python3.11 python3.12 python3.13 python3; do
        if command -v "$cand" >/dev/null 2>&1 && \
           "$cand" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' 2>/dev/null; then
            command -v "$cand"; return
        fi
    done
    echo "setup_pyharm_env: no Python >= 3.11 found (pyHarm-os needs it); set PYHARM_PYTHON" >&2
    exit 1
}

py="$(pick_python)"
echo "setup_pyharm_env: interpreter $py ($("$py" --version 2>&1)) -> $venv"
if [[ ! -x "$venv/bin/python" ]]; then
    "$py" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "pyHarm-os==$version"
# importing pyHarm writes ./.pyHarm/context.json and ~/.pyHarm/settings.json: check the
# install from the venv's scratch folders (where peer_pyharm.py / bench_peer.py run it)
mkdir -p "$venv/run" "$venv/home"
cd "$venv/run"
HOME="$venv/home" "$venv/bin/python" - <<'EOF'
import importlib.metadata as md
import numpy, scipy, numba, jax
import pyHarm
print("setup_pyharm_env: pyHarm-os", md.version("pyHarm-os"), "| numpy", numpy.__version__,
      "| scipy", scipy.__version__, "| numba", numba.__version__, "| jax", jax.__version__)
EOF
# No kernel is compiled here: the first peer_pyharm.py run compiles pyHarm's numba kernels
# (~13 s at nt = 512) in its warm-up, which has its own timeout (WARMUP_TIMEOUT_S).
