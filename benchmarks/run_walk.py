"""The walk of ``auv-cosim run`` from its arguments to the first step, module by module.

``python benchmarks/run_walk.py [--system FILE.ssp] [--show] [RUN OPTION ...]`` runs
``auv-cosim run --stop-time 1 --no-plot --out TMP`` (plus the options given) in this process
under ``sys.settrace`` and follows every call from one of the project's modules (``cosim``,
``fmu_src``, ``auv_model``, ``controller``) into another, from ``main`` to the first
communication step (the compiled loop's first block, or the first ``do_step``).

* a *stop* is a call site that crosses from one module into another: the pair (calling
  function, called function), counted once however often the call repeats (a loop over the
  components calls one site many times);
* a *visit* of a module is a stop into it; the walk visits a module "once" when every stop
  into it but the first comes from the module that called it first;
* a *climb* is a stop into a module that is already on the call stack: a lower room calling
  back up into one the walk came through.

Calls made while a module is being imported (deferred imports) are left out; the FMUs' own
Python code runs from their unpacked archives and is not the project's source, so it is left
out too. The FMUs are those built into the cache by ``auv-cosim build`` for this version (built
first, outside the walk, if needed), unless ``--system`` names a system file.
"""

from __future__ import annotations

import argparse
import collections
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_root = ROOT  # the source tree walked (--root)
PACKAGES = ("cosim", "fmu_src", "auv_model", "controller", "timegrid")
#: Modules of those packages that run inside an FMU, not in the run's walk.
FMU_RUNTIME = ("fmu_src.native",)
#: Where the walk ends: (module, qualified function name) of the first step.
FIRST_STEP = {("cosim.engine.loop", "CompiledLoop.run"), ("cosim.engine.fmi", "Fmi2Instance.do_step"),
              ("cosim.engine.fmi", "Fmi3Instance.do_step")}


#: Frames that are part of the function around them (comprehensions, lambdas), or of an import.
INLINE = ("<module>", "<genexpr>", "<listcomp>", "<dictcomp>", "<setcomp>", "<lambda>")


class _Reached(Exception):
    pass


def _module(frame) -> str | None:
    """The project module a frame runs in (None for the standard library, fmpy, the FMUs, ...)."""
    path = Path(frame.f_code.co_filename)
    try:
        relative = path.resolve().relative_to(_root)
    except ValueError:
        return None
    if relative.parts[0] not in PACKAGES:
        return None
    name = ".".join(relative.with_suffix("").parts).removesuffix(".__init__")
    return None if name.startswith(FMU_RUNTIME) else name


class Walk:
    """The functions of the project entered from ``main`` on, each the first time it is called."""

    def __init__(self, base) -> None:
        self.base = base  # the frame that starts the walk: its callers are not looked at
        self.stops: list[tuple[str, str]] = []  # (module, qualified function name), in the order first entered
        self._seen: set[tuple[str, str]] = set()

    def trace(self, frame, event, arg):
        if event != "call" or frame.f_code.co_name in INLINE:
            return None
        module = _module(frame)
        if module is None:
            return None
        key = (module, frame.f_code.co_qualname)
        if key in FIRST_STEP:
            raise _Reached
        outer = frame.f_back
        while outer is not None and outer is not self.base:
            if outer.f_code.co_name == "<module>":
                return None  # an import running module code
            outer = outer.f_back
        if key not in self._seen:
            self._seen.add(key)
            self.stops.append(key)
        return None

    def visits(self) -> list[str]:
        """The modules in the order the walk goes through them: one entry per stretch of stops
        in one module."""
        runs: list[str] = []
        for module, _ in self.stops:
            if not runs or runs[-1] != module:
                runs.append(module)
        return runs


def _system(given: str | None) -> str:
    if given:
        return given
    from cosim.spiral.build import SPIRAL_SSP, cached_build

    return str(cached_build() / SPIRAL_SSP)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--system", help="the system file to run (default: the spiral system of the build cache)")
    parser.add_argument("--show", action="store_true", help="list every stop")
    parser.add_argument("--root", type=Path, default=ROOT,
                        help="the source tree to walk, e.g. an unpacked 'git archive main' (default: this one)")
    options, extra = parser.parse_known_args(argv)
    global _root
    _root = options.root.resolve()
    sys.path.insert(0, str(_root))
    from cosim.cli.commands import main as auv_cosim

    if not Path(auv_cosim.__code__.co_filename).resolve().is_relative_to(_root):
        print(f"cosim is imported from {auv_cosim.__code__.co_filename}, not from {_root}", file=sys.stderr)
        return 1

    system = _system(options.system)
    with tempfile.TemporaryDirectory(prefix="run_walk_") as out:
        args = ["run", *(["--system", system] if options.system else []), "--stop-time", "1", "--no-plot",
                "--out", out, *extra]
        walk = Walk(sys._getframe())
        sys.settrace(walk.trace)
        try:
            auv_cosim(args)
            reached = False
        except _Reached:
            reached = True
        finally:
            sys.settrace(None)
    if not reached:
        print("the run ended without a step", file=sys.stderr)
        return 1
    runs = walk.visits()
    visits = collections.Counter(runs)
    if options.show:
        previous, left = None, set()
        for module, function in walk.stops:
            if module != previous:
                print(f"{module}{'   (again)' if module in left else ''}")
                left.add(previous)
            print(f"    {function}")
            previous = module
    print(f"auv-cosim {' '.join(args[:1] + args[3 if options.system else 1:])}")
    print(f"{len(walk.stops)} functions in {len(visits)} modules; {len(runs)} visits, "
          f"{len(runs) - len(visits)} of them back to a module already left")
    print("visits: " + ", ".join(f"{m} {n}" for m, n in visits.most_common()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
