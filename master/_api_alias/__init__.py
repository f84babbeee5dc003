"""``evo_iupg.api``, the Python API over run directories and campaigns, ``open_run(DIR)`` and
``open_campaign(DIR)``, implemented in :mod:`evo_iupg.master.api` (docs/api.md). This
folder is installed as ``evo_iupg.api`` (pyproject.toml's package-dir): it lives under
master/ so that what copies master/ (the image's build) brings it along."""

from evo_iupg.master.api import (
    Campaign,
    EventLog,
    Run,
    is_campaign,
    open_campaign,
    open_run,
)

__all__ = ["Campaign", "EventLog", "Run", "is_campaign", "open_campaign", "open_run"]
