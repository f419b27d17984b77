"""The operator dashboard (viser): see docs/dashboard.md."""

from server.dashboard.dashboard import Dashboard

__all__ = ["Dashboard"]
