from __future__ import annotations

import sys
from pathlib import Path

# the synthetic test task is importable as "synthetic:SyntheticTask"
sys.path.insert(0, str(Path(__file__).parent))

# The files that take longest, longest first. Two test processes take whole files in
# collection order (pytest-xdist --dist loadfile), so a long file collected last (alphabetical
# order puts the soak near the end) runs alone at the end; starting the long ones first
# evens the two processes out.
LONG_FIRST = (
    "test_analysis.py",
    "test_orders.py",
    "test_arm.py",
    "test_soak.py",
    "test_faults.py",
    "test_relay.py",
    "test_campaign.py",
    "test_gym.py",
)


def pytest_collection_modifyitems(items: list) -> None:
    def rank(item) -> int:
        name = Path(str(item.fspath)).name
        return LONG_FIRST.index(name) if name in LONG_FIRST else len(LONG_FIRST)

    items.sort(key=rank)  # stable: within a file, and among the rest, the order is kept
