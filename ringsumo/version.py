"""The installed ringsumo's version, defined once: ``ringsumo.__version__``, ``ringsumo --version`` and the
provenance record (ringsumo.provenance) read it. A leaf: it imports nothing of ringsumo."""

from importlib import metadata

try:
    VERSION = metadata.version("ringsumo")
except metadata.PackageNotFoundError:  # a source tree that was never installed
    VERSION = "unknown"
