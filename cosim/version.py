"""The installed version of the project."""

from importlib import metadata

#: The version reported when the package runs from a source tree that is not installed.
UNKNOWN = "0+unknown"


def package_version() -> str:
    """The version of the installed ``auv-cosim`` distribution, or :data:`UNKNOWN`."""
    try:
        return metadata.version("auv-cosim")
    except metadata.PackageNotFoundError:
        return UNKNOWN
