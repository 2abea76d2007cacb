"""TypedEcho as an FMI 3.0 co-simulation slave (pythonfmu3); the logic is typed_echo_adapter."""

from fmu_src.slave3 import Fmi3Slave
from typed_echo_adapter import TypedEchoAdapter


class TypedEcho(TypedEchoAdapter, Fmi3Slave):
    """Real, Boolean, Integer and String variables."""
