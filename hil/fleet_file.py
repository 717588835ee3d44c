"""The fleet file's former home: its names now live in the ``hil.fleet`` package.

Every module of this repository imports ``hil.fleet``; this module re-exports its API for code
written against the old name (branches in flight when the package was split out).
"""

from hil.fleet import *  # noqa: F403
from hil.fleet import __all__  # noqa: F401
