from __future__ import annotations

import sys
from pathlib import Path

# the synthetic test task is importable as "synthetic:SyntheticTask"
sys.path.insert(0, str(Path(__file__).parent))
