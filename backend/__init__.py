"""ReachAssist: assist-as-needed robotic rehabilitation of the arm."""

from importlib.metadata import PackageNotFoundError, version

from backend import native

try:
    __version__ = version("reachassist")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

# the compiled 1 kHz loop, when a current build exists (before any of its modules is imported)
native.install()
