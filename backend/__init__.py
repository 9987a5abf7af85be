"""ReachAssist: assist-as-needed robotic rehabilitation of the arm."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("reachassist")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
