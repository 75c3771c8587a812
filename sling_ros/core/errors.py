"""Typed exceptions of the sling core; callers (CLI, nodes) decide what to do with them."""


class SlingError(Exception):
    """Base class of every error the core raises on purpose."""


class ConfigError(SlingError, ValueError):
    """A mission configuration value is missing, unknown, of the wrong type or out of range."""


class CommandError(SlingError, ValueError):
    """An actuator command is not a finite number and cannot be integrated."""


class InfeasibleError(SlingError):
    """A law or schedule has no solution for the configured mission (e.g. Eq. 43 has no root)."""
