"""The walk of ``auv-cosim run`` from its arguments to the first step, module by module.

``python benchmarks/run_walk.py [--system FILE.ssp] [--root TREE] [--show] [RUN OPTION ...]`` runs
``auv-cosim run --stop-time 1 --no-plot --out TMP`` (plus the options given) in this process
under ``sys.settrace``, from ``main`` to the first communication step (the compiled loop's first
block, or the first ``do_step``), and follows every call of a function of the project's packages
(``cosim``, ``fmu_src``, ``auv_model``, ``controller``; the FMUs' own code is left
out, and so is code run while a module is imported):

* a *stop* is a call site: the line it is called from and the function called, counted once
  however often it runs (a loop over the components calls one site many times); the last
  line counts the stops that cross from one module into another, by the module entered;
* a *visit* is a stretch of stops in one module. A visit to a module that is on the call stack
  is a *climb back up* (the walk returns to a caller); a visit to a module the walk left
  before and that is not on the stack is *back into a module left before*: the walk visits
  each module once where those are none.

``--root`` walks another source tree, e.g. ``mkdir /tmp/main && git archive main | tar -x -C
/tmp/main`` then ``--root /tmp/main`` for the code of ``main``. The FMUs are those the build
cache holds for that code (built first, outside the walk, if needed), unless ``--system``
names a system file. ``--show`` lists every visit and its stops.
"""

from __future__ import annotations

import argparse
import collections
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_root = ROOT  # the source tree walked (--root)
PACKAGES = ("cosim", "fmu_src", "auv_model", "controller")
#: Modules of those packages that run inside an FMU, not in the run's walk.
FMU_RUNTIME = ("fmu_src.native",)
#: Where the walk ends: (module, qualified function name) of the first step (the compiled loop's
#: first block, which the loop's class was called before the renaming of "native" to "compiled").
FIRST_STEP = {("cosim.engine.loop", "CompiledLoop.run"), ("cosim.engine.loop", "NativeLoop.run"),
              ("cosim.engine.fmi", "Fmi2Instance.do_step"), ("cosim.engine.fmi", "Fmi3Instance.do_step")}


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
    """The calls of the project's functions from ``main`` on, each call site once."""

    def __init__(self, base) -> None:
        self.base = base  # the frame that starts the walk: its callers are not looked at
        self.stops: list[tuple[str, str]] = []  # (module, qualified function name) called, each call site once
        self._seen: set[tuple[tuple[str, int] | None, tuple[str, str]]] = set()
        self.sites: list[tuple[str, int] | None] = []  # where each stop was called from (module, line)
        #: one entry per stretch of stops in one module: (module, "first" visit, "return" to a
        #: module on the call stack, or "again": back into a module left before)
        self.visits: list[tuple[str, str]] = []
        self._visited: set[str] = set()

    def trace(self, frame, event, arg):
        if event != "call" or frame.f_code.co_name in INLINE:
            return None
        module = _module(frame)
        if module is None:
            return None
        key = (module, frame.f_code.co_qualname)
        if key in FIRST_STEP:
            raise _Reached
        outer, above, site = frame.f_back, set(), None
        while outer is not None and outer is not self.base:
            if outer.f_code.co_name == "<module>":
                return None  # an import running module code
            found = _module(outer)
            if site is None and found is not None:
                site = (found, outer.f_lineno)  # the call site: the nearest project frame's line
            above.add(found)
            outer = outer.f_back
        if (site, key) not in self._seen:
            self._seen.add((site, key))
            self.stops.append(key)
            self.sites.append(site)
            if not self.visits or self.visits[-1][0] != module:
                kind = "return" if module in above else "again" if module in self._visited else "first"
                self.visits.append((module, kind))
                self._visited.add(module)
        return None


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
    kinds = collections.Counter(kind for _, kind in walk.visits)
    again = collections.Counter(module for module, kind in walk.visits if kind == "again")
    if options.show:
        stops = iter(zip(walk.stops, walk.sites))
        stop, site = next(stops)
        for module, kind in walk.visits:
            print(f"{module}{'' if kind == 'first' else f'   ({kind})'}")
            while stop is not None and stop[0] == module:
                print(f"    {stop[1]}" + (f"   (from {site[0]}:{site[1]})" if site else ""))
                stop, site = next(stops, (None, None))
    print(f"auv-cosim {' '.join(args[:1] + args[3 if options.system else 1:])}")
    print(f"{len(walk.stops)} stops in {kinds['first']} modules; {len(walk.visits)} visits: "
          f"{kinds['return']} climbs back up to a caller, {kinds['again']} times back into a module left before")
    print("back into: " + (", ".join(f"{m} {n}" for m, n in again.most_common()) or "none"))
    crossing = [(site, stop) for stop, site in zip(walk.stops, walk.sites) if site and site[0] != stop[0]]
    into = collections.Counter(stop[0] for _, stop in crossing)
    print(f"{len(crossing)} of the stops cross from one module into another: "
          + ", ".join(f"{m} {n}" for m, n in into.most_common()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
