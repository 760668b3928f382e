"""The former name of :mod:`mecanum_env.optional`, kept while :mod:`mecanum_env.sb3` imports it."""

from .optional import OptionalImport, try_import

__all__ = ["OptionalImport", "try_import"]
