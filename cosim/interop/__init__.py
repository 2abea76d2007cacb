"""Runs of an SSP system in third-party masters (libcosim, ecos), for comparison with the engine."""
