"""Protocol C latency of SILM vs SILM without SI vs constant velocity (thin wrapper).

Usage: ``python bench/silm_latency.py [--json] [--agents 8,32,64,128] [--threads 1,2]``
(same options as ``silm bench latency``).
"""

from __future__ import annotations

import sys

from silm.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "latency", *sys.argv[1:]]))
