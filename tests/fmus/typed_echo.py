"""TypedEcho as an FMI 2.0 co-simulation slave (pythonfmu); the logic is typed_echo_adapter."""

from fmu_src.slave import Fmi2Slave
from typed_echo_adapter import TypedEchoAdapter


class TypedEcho(TypedEchoAdapter, Fmi2Slave):
    """Real, Boolean, Integer and String variables."""
