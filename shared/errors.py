"""One root error for Voyageur; each subclass also inherits the builtin it refines.

A user error carries a message that names what is wrong and how to fix it, so that the command
line and the API can show it as it is, without a traceback.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "InstanceError",
    "LimitError",
    "PolicyError",
    "StartStateError",
    "VoyageurError",
]


class VoyageurError(Exception):
    """Root of every error Voyageur raises on purpose."""


class InstanceError(VoyageurError, ValueError):
    """A PCCTP instance is malformed: the message names the field and the fix."""


class LimitError(InstanceError):
    """An instance is well formed but larger than the solver's stated limits."""


class StartStateError(VoyageurError, ValueError):
    """A mid-mission start state does not fit its instance."""


class PolicyError(VoyageurError, ValueError):
    """A policy document is malformed or does not fit its instance."""


class ConfigError(VoyageurError, ValueError):
    """A setting, option or file a process was given cannot be used as it is."""
