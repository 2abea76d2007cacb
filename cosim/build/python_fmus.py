"""Build the project's FMUs, as FMI 2.0 (pythonfmu) or FMI 3.0 (pythonfmu3) co-simulation FMUs,
and complete their modelDescription.xml.

Both flavours are built from the same adapters (:mod:`fmu_src.adapters`), bound to pythonfmu
by the scripts ``auv_plant.py``, ... and to pythonfmu3 by ``auv_plant_fmi3.py``, ... Every FMU
of either flavour bundles the same ``auv_model``, ``controller`` and ``fmu_src`` files, so
that the one interpreter that serves all pythonfmu and pythonfmu3 FMUs of a process imports
identical packages whichever FMU loads first (docs/fmi-notes.md); the scripts,
the only files that differ, have distinct module names.

pythonfmu 0.7.0 writes neither ``dependencies`` nor ``<InitialUnknowns>``
(docs/fmi-notes.md), no units and start values with 16 digits; pythonfmu3 0.3.4 writes ``<Output>`` and
``<InitialUnknown>`` without ``dependencies``. :func:`complete_model_description` adds, for
either FMI version, the ``<ModelStructure>`` that says which outputs depend on which inputs,
``<UnitDefinitions>`` with ``unit`` attributes, and repr-exact start values from the
parameter tables.
"""

from __future__ import annotations

import importlib
import inspect
import json
import shutil
import tempfile
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from lxml import etree

import auv_model
import controller
import fmu_src
from auv_model import parameter_table, settings_table
from auv_model.current import current_table
from controller import parameter_table as controller_table
from controller.mission import mission_parameter_table
from controller.reference import reference_table

from fmu_src import interface
from fmu_src.interface import derivative_name
from fmu_src.adapters import BOOLEAN, INTEGER, REAL, START_VALUES_FILE, STRING, AdapterCore, typed_value, variable_kind

from .native_layer import install_layer, unavailable_reason, warn_unavailable
from .units import si_unit, unit_name

#: The folder of the slave scripts and of the runtime the FMUs bundle.
HERE = Path(fmu_src.__file__).parent


class BuildError(RuntimeError):
    """An FMU could not be built; the message says which and why."""


#: The FMI versions the project builds FMUs for.
FMI_VERSIONS = (2, 3)


@dataclass(frozen=True)
class AdapterSpec:
    model_name: str
    script: Path  # the FMI 2.0 (pythonfmu) slave script
    #: output name -> names of the inputs it depends on directly (in model exchange, at any time; in
    #: co-simulation at communication points, where a dependency may be conservative)
    output_dependencies: Mapping[str, tuple[str, ...]]
    #: output name -> names of the knowns (inputs, parameters) it depends on at initialization
    initial_dependencies: Mapping[str, tuple[str, ...]]
    fmi3_script: Path | None = None  # the FMI 3.0 (pythonfmu3) slave script
    #: model exchange (an FMU that offers it): output name -> the continuous states (outputs
    #: themselves) it depends on; the states are the keys mapped to themselves, and each has a
    #: derivative ``der(<state>)``, which depends on every state and input
    state_dependencies: Mapping[str, tuple[str, ...]] | None = None

    @property
    def states(self) -> tuple[str, ...]:
        """The continuous states of model exchange ((): co-simulation only)."""
        deps = self.state_dependencies or {}
        return tuple(name for name, on in deps.items() if on == (name,))

    def script_for(self, fmi_version: int) -> Path:
        script = self.script if fmi_version == 2 else self.fmi3_script
        if script is None:
            raise BuildError(f"{self.model_name} has no FMI {fmi_version}.0 slave script")
        return script


def _units_of_tables(*tables) -> dict[str, str]:
    return {name: unit for table in tables for name, _, unit, _ in table}


def _start_values(*tables) -> dict[str, object]:
    return {name: default for table in tables for name, default, _, _ in table}


_ALL_CONTROLLER_PARAMS = tuple(r[0] for r in controller_table()) + tuple(r[0] for r in parameter_table())
_REFERENCE_PARAMS = tuple(r[0] for r in reference_table())
_CURRENT_PARAMS = tuple(r[0] for r in current_table())
_MISSION_PARAMS = tuple(r[0] for r in mission_parameter_table()) + tuple(r[0] for r in parameter_table())

#: nu_r = nu_1 - R(phi, theta, psi)^T v_c: the attitude and the body velocity it takes (surge does
#: not depend on the roll angle)
_NU_R_STATES = {"nu_r.u": ("eta.theta", "eta.psi", "nu.u"), "nu_r.v": ("eta.phi", "eta.theta", "eta.psi", "nu.v"),
                "nu_r.w": ("eta.phi", "eta.theta", "eta.psi", "nu.w")}
_INITIAL_STATES = dict(zip(interface.ETA + interface.NU, interface.ETA0 + interface.NU0))

ADAPTERS: dict[str, AdapterSpec] = {
    "AUVPlant": AdapterSpec(
        "AUVPlant",
        HERE / "auv_plant.py",
        # the state outputs depend on no input; nu_r on the current input v_c (in model exchange; at a
        # communication point of co-simulation it is that of the current the step integrated with)
        {**{name: () for name in interface.ETA + interface.NU}, **{name: interface.V_C for name in interface.NU_R}},
        {
            **{name: (_INITIAL_STATES[name],) for name in interface.ETA + interface.NU},
            **{name: (*(_INITIAL_STATES[x] for x in on), *interface.V_C) for name, on in _NU_R_STATES.items()},
        },
        HERE / "auv_plant_fmi3.py",
        {**{name: (name,) for name in interface.ETA + interface.NU}, **_NU_R_STATES},
    ),
    "BacksteppingController": AdapterSpec(
        "BacksteppingController",
        HERE / "backstepping_controller.py",
        {
            **{name: interface.CONTROLLER_INPUTS for name in interface.CONTROLLER_OUTPUTS},
            **{f"e.{c}": (f"eta.{c}", f"p_d.{c}") for c in "xyz"},
            # the current observer: position, attitude and the water-relative velocity
            **{name: interface.ETA + interface.NU_R for name in interface.V_C_HAT},
        },
        {name: interface.CONTROLLER_INPUTS + _ALL_CONTROLLER_PARAMS for name in interface.CONTROLLER_OUTPUTS},
        HERE / "backstepping_controller_fmi3.py",
    ),
    "SpiralReference": AdapterSpec(
        "SpiralReference",
        HERE / "spiral_reference.py",
        {name: () for name in interface.REFERENCE_OUTPUTS},
        {name: _REFERENCE_PARAMS for name in interface.REFERENCE_OUTPUTS},
        HERE / "spiral_reference_fmi3.py",
    ),
    "OceanCurrent": AdapterSpec(
        "OceanCurrent",
        HERE / "ocean_current.py",
        {name: () for name in interface.CURRENT},
        {name: _CURRENT_PARAMS for name in interface.CURRENT},
        HERE / "ocean_current_fmi3.py",
    ),
    "WaypointReference": AdapterSpec(
        "WaypointReference",
        HERE / "waypoint_reference.py",
        {name: () for name in interface.WAYPOINT_REFERENCE_OUTPUTS},
        {name: _MISSION_PARAMS for name in interface.WAYPOINT_REFERENCE_OUTPUTS},
        HERE / "waypoint_reference_fmi3.py",
    ),
}

#: The FMUs of the spiral system, which :func:`build_all` builds.
SPIRAL_MODELS = ("AUVPlant", "BacksteppingController", "SpiralReference", "OceanCurrent")

UNITS = {**interface.UNITS, **_units_of_tables(parameter_table(), settings_table(), controller_table(), reference_table(),
                                                current_table(), mission_parameter_table()),
         "time": "s"}
STARTS = _start_values(parameter_table(), settings_table(), controller_table(), reference_table(), current_table(),
                       mission_parameter_table())


def base_unit_exponents(unit: str) -> dict[str, int]:
    """The non-zero SI base-unit exponents of a unit such as 'kg.m2/s', 'N.m' or '1/s'
    (parsed by :func:`cosim.build.units.si_unit`); a unit that is not a plain product of SI base
    units is a :class:`BuildError`."""
    parsed = si_unit(unit)
    if parsed is None or parsed.factor != 1.0:
        raise BuildError(f"cannot express unit {unit!r} as a product of SI base units")
    return dict(parsed.exponents)


def _format_start(value: object) -> str:
    """A start value as the model description writes it: exact for a Real (``repr``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, str)):
        return str(value)
    return repr(float(value))


def _set_start(typed, value: object, fmi3: bool) -> None:
    """Set the start value of a variable's typed element: an attribute, except an FMI 3.0
    String's, which is a ``<Start value=.../>`` child."""
    if fmi3 and typed.tag == "String":
        for old in typed.findall("Start"):
            typed.remove(old)
        etree.SubElement(typed, "Start", value=_format_start(value))
    else:
        typed.set("start", _format_start(value))


@dataclass(frozen=True)
class ModelStructure:
    """An FMU's ``<ModelStructure>`` by variable name, for either FMI version: (unknown,
    dependencies) pairs, ``None`` for "depends on every known"."""

    outputs: tuple[tuple[str, tuple[str, ...]], ...]
    derivatives: tuple[tuple[str, tuple[str, ...]], ...]
    initial_unknowns: tuple[tuple[str, tuple[str, ...] | None], ...]


def model_structure(spec: AdapterSpec, outputs: Iterable[str], inputs: Iterable[str],
                    model_exchange: bool = False) -> ModelStructure:
    """The model structure of an FMU of ``spec`` with these outputs and inputs (in declaration
    order); with ``model_exchange`` also its continuous states' derivatives, which depend on every
    state and input, and the outputs' dependencies on the states (an output that is a state depends
    on nothing: it is the state)."""
    outputs, inputs = list(outputs), list(inputs)
    states = spec.states if model_exchange else ()

    def depends(name: str) -> tuple[str, ...]:
        on_states = () if not model_exchange or name in states else (spec.state_dependencies or {}).get(name, ())
        return (*on_states, *spec.output_dependencies[name])

    derivatives = tuple((derivative_name(x), (*states, *inputs)) for x in states)
    initial = [(name, tuple(spec.initial_dependencies[name])) for name in outputs]
    initial += [(name, None) for name, _ in derivatives]
    return ModelStructure(tuple((name, depends(name)) for name in outputs), derivatives, tuple(initial))


def complete_model_description(xml: bytes, spec: AdapterSpec, start_values: Mapping[str, object] | None = None,
                               *, model_exchange: bool = False) -> bytes:
    """Add ModelStructure dependencies, InitialUnknowns, units and exact start values
    (the tables' defaults, or ``start_values`` where given) to an FMI 2.0 or 3.0 model
    description; with ``model_exchange`` (an FMU whose binary has the native layer and whose
    adapter has the model-exchange protocol) also ``<ModelExchange>``, the ``derivative``
    attributes of the derivative variables and their ``<Derivatives>``.

    FMI 2.0 refers to variables by their 1-based index in ``<ModelVariables>`` and keeps a
    variable's attributes on its type element (``<Real>``); FMI 3.0 refers to them by value
    reference and keeps everything on the variable element (``<Float64>``).
    """
    # the model's own tables where it has them: two FMUs may have parameters of one name (the
    # current's and the mission's speed) with other defaults
    table = interface.PARAMETER_TABLES.get(spec.model_name)
    units = UNITS if table is None else {**interface.UNITS, **_units_of_tables(table), "time": "s"}
    starts = {**(STARTS if table is None else _start_values(table)), **(start_values or {})}
    root = etree.fromstring(xml)
    fmi3 = root.get("fmiVersion", "").startswith("3.")
    variables = [v for v in root.find("ModelVariables") if isinstance(v.tag, str)]  # not comments
    if fmi3:
        ref_of = {v.get("name"): v.get("valueReference") for v in variables}
        typed_of = {v.get("name"): v for v in variables}
        real_tag = "Float64"
    else:
        variables = [v for v in variables if v.tag == "ScalarVariable"]
        ref_of = {v.get("name"): str(i + 1) for i, v in enumerate(variables)}
        typed_of = {v.get("name"): v[0] for v in variables}
        real_tag = "Real"
    used_units: set[str] = set()
    for v in variables:
        name = v.get("name")
        typed = typed_of[name]
        if typed.tag == real_tag and units.get(name):
            typed.set("unit", unit_name(units[name]))
            used_units.add(unit_name(units[name]))
        if name in starts and v.get("causality") == "parameter":
            _set_start(typed, starts[name], fmi3)

    old_defs = root.find("UnitDefinitions")
    if old_defs is not None:
        root.remove(old_defs)
    if used_units:
        defs = etree.Element("UnitDefinitions")
        for unit in sorted(used_units):
            u = etree.SubElement(defs, "Unit", name=unit)
            exps = base_unit_exponents(unit)
            etree.SubElement(u, "BaseUnit", {k: str(v) for k, v in exps.items()})
        root.find("CoSimulation").addnext(defs)

    def ref(names: Iterable[str]) -> str:
        return " ".join(ref_of[n] for n in names)

    outputs = [v.get("name") for v in variables if v.get("causality") == "output"]
    inputs = [v.get("name") for v in variables if v.get("causality") == "input"]
    if model_exchange:
        _add_model_exchange(root, spec, ref_of, typed_of)
    shape = model_structure(spec, outputs, inputs, model_exchange)
    old = root.find("ModelStructure")
    structure = etree.Element("ModelStructure")
    if fmi3:  # <Output>..., <ContinuousStateDerivative>..., then <InitialUnknown>... (FMI 3.0 schema order)
        for tag, unknowns in (("Output", shape.outputs), ("ContinuousStateDerivative", shape.derivatives),
                              ("InitialUnknown", shape.initial_unknowns)):
            for name, on in unknowns:
                attributes = {"valueReference": ref_of[name]}
                if on is not None:
                    attributes["dependencies"] = ref(on)
                etree.SubElement(structure, tag, attributes)
    else:
        for tag, unknowns in (("Outputs", shape.outputs), ("Derivatives", shape.derivatives),
                              ("InitialUnknowns", sorted(shape.initial_unknowns, key=lambda u: int(ref_of[u[0]])))):
            if not unknowns:
                continue
            group = etree.SubElement(structure, tag)
            for name, on in unknowns:
                attributes = {"index": ref_of[name]}
                if on is not None:
                    attributes["dependencies"] = ref(on)
                etree.SubElement(group, "Unknown", attributes)
    old.getparent().replace(old, structure)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


#: The capabilities of model exchange of the project's Python FMUs (with the native layer), per FMI version.
_MODEL_EXCHANGE_ATTRIBUTES = {
    2: {"needsExecutionTool": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true", "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true", "providesDirectionalDerivative": "false",
        "completedIntegratorStepNotNeeded": "true"},
    3: {"needsExecutionTool": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": "true", "canSerializeFMUState": "true", "providesDirectionalDerivatives": "false",
        "needsCompletedIntegratorStep": "false"},
}


def _add_model_exchange(root, spec: AdapterSpec, ref_of: Mapping[str, str], typed_of) -> None:
    """``<ModelExchange>`` (before ``<CoSimulation>``, the same binary) and the ``derivative``
    attribute of each state's derivative variable."""
    fmi3 = root.get("fmiVersion", "").startswith("3.")
    co_simulation = root.find("CoSimulation")
    for old in root.findall("ModelExchange"):
        root.remove(old)
    element = etree.Element("ModelExchange", modelIdentifier=co_simulation.get("modelIdentifier"),
                            **_MODEL_EXCHANGE_ATTRIBUTES[3 if fmi3 else 2])
    co_simulation.addprevious(element)
    if not fmi3:
        root.set("numberOfEventIndicators", "0")
    for state in spec.states:
        name = derivative_name(state)
        if name not in typed_of:
            raise BuildError(f"{spec.model_name} has no variable {name} for the derivative of its state {state}")
        typed_of[name].set("derivative", ref_of[state])


def complete_fmu(fmu: Path, spec: AdapterSpec, start_values: Mapping[str, object] | None = None,
                 *, model_exchange: bool = False) -> None:
    """Rewrite a pythonfmu or pythonfmu3 FMU's modelDescription.xml in place (see
    :func:`complete_model_description`), compressing every member."""
    tmp = fmu.with_suffix(".tmp")
    try:
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                data = src.read(item.filename)
                if item.filename == "modelDescription.xml":
                    data = complete_model_description(data, spec, start_values, model_exchange=model_exchange)
                item.compress_type = zipfile.ZIP_DEFLATED
                dst.writestr(item, data)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(fmu)


#: What the FMUs need of fmu_src: the same files in every FMU of either FMI version, so that
#: the one interpreter all pythonfmu and pythonfmu3 FMUs of a process share imports an
#: identical ``fmu_src`` whichever loads first.
FMU_SRC_RUNTIME = frozenset({"__init__.py", "interface.py", "adapters.py", "mission_adapter.py", "slave.py", "slave3.py"})


def build_fmu(model_name: str, out_dir: Path, start_values: Mapping[str, object] | None = None,
              *, fmi_version: int = 2, native_layer: bool = True) -> Path:
    """Build one of the FMUs of :data:`ADAPTERS` (``AUVPlant``, ``BacksteppingController``,
    ``SpiralReference``, ``OceanCurrent``, ``WaypointReference``) into ``out_dir/<model_name>.fmu``, bundling the pure packages
    (unique module names, all in resources/): an FMI 2.0 FMU with pythonfmu, or with ``fmi_version=3`` an FMI 3.0
    FMU with pythonfmu3.

    ``start_values`` ({parameter name: value}) builds the FMU with other parameter defaults
    (a plant of another vehicle, say); they are stored in ``resources/start_values.json``
    and become the start values of its model description.

    ``native_layer`` (the default) replaces pythonfmu's binary by the project's native FMI
    layer (:mod:`cosim.build.native_layer`), which runs the FMU in any host; ``False`` keeps
    pythonfmu's binary.
    """
    try:
        spec = ADAPTERS[model_name]
    except KeyError:
        raise BuildError(f"unknown FMU {model_name!r}; the project builds {sorted(ADAPTERS)}") from None
    if fmi_version not in FMI_VERSIONS:
        raise BuildError(f"FMI version {fmi_version!r} is not supported; the project builds FMI "
                         f"{' and '.join(f'{v}.0' for v in FMI_VERSIONS)} FMUs")
    source = spec.script_for(fmi_version)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    packages = [Path(auv_model.__file__).parent, Path(controller.__file__).parent, HERE]
    with tempfile.TemporaryDirectory(prefix="auv_cosim_build_") as tmp:
        # copy the sources without caches so the FMU holds exactly the package files
        staged = []
        for pkg in packages:
            dst = Path(tmp) / pkg.name
            shutil.copytree(pkg, dst, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            staged.append(dst)
        # of fmu_src, the FMU needs only the adapter runtime (the script goes top level; no C sources)
        for extra in (Path(tmp) / "fmu_src").iterdir():
            if extra.name not in FMU_SRC_RUNTIME:
                shutil.rmtree(extra) if extra.is_dir() else extra.unlink()
        script = Path(tmp) / "script" / source.name  # the slave module, top level in resources/
        script.parent.mkdir()
        shutil.copy2(source, script)
        start_values = checked_start_values(model_name, start_values or {})
        if start_values:
            overrides = Path(tmp) / "script" / START_VALUES_FILE
            overrides.write_text(json.dumps(start_values, indent=1))
            staged.append(overrides)
        try:
            fmu = _run_builder(fmi_version, script, out_dir / f"{model_name}.fmu", staged)
        except OSError as exc:  # a full disk, say: the FMU being written is the file to name
            raise OSError(exc.errno, exc.strerror or str(exc), str(out_dir / f"{model_name}.fmu")) from None
        except Exception as exc:
            tool = "pythonfmu" if fmi_version == 2 else "pythonfmu3"
            raise BuildError(f"{tool} could not build {model_name}: {exc}") from exc
    fmu = Path(fmu)
    try:
        # model exchange is the native layer's (pythonfmu's binary offers co-simulation only)
        complete_fmu(fmu, spec, start_values, model_exchange=native_layer and bool(spec.states))
        if native_layer:
            install_layer(fmu)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(fmu)) from None
    return fmu


def _run_builder(fmi_version: int, script: Path, dest: Path, project_files: list[Path]) -> Path:
    if fmi_version == 2:
        from pythonfmu.builder import FmuBuilder

        return Path(FmuBuilder.build_FMU(
            script, dest=dest, project_files=project_files,
            canGetAndSetFMUstate=True, canSerializeFMUstate=True,
        ))
    from pythonfmu3.builder import FmuBuilder as Fmu3Builder

    # pythonfmu3 names the FMU after the model and takes a folder; build aside, then move
    with tempfile.TemporaryDirectory(prefix="auv_cosim_fmi3_") as out:
        built = Path(Fmu3Builder.build_FMU(
            script, dest=out, project_files=project_files,
            canGetAndSetFMUState=True, canSerializeFMUState=True,
            canHandleVariableCommunicationStepSize=True,
        ))
        dest.parent.mkdir(parents=True, exist_ok=True)
        return Path(shutil.move(str(built), str(dest)))


def built_start_values(fmu: Path) -> dict[str, object]:
    """The parameter defaults an FMU of this project was built with where they differ from
    the tables (its ``resources/start_values.json``); ``{}`` if none."""
    with zipfile.ZipFile(fmu) as archive:
        member = f"resources/{START_VALUES_FILE}"
        if member not in archive.namelist():
            return {}
        return dict(json.loads(archive.read(member)))


#: The parameters of each FMU (FMU name -> default), for checking build-time start values.
PARAMETERS = {model: _start_values(rows) for model, rows in interface.PARAMETER_TABLES.items()}


def checked_start_values(model_name: str, values: Mapping[str, object]) -> dict[str, object]:
    """``values`` ({parameter: value}) as the parameter defaults of the FMU ``model_name``: each of
    its parameters and of the type of its default, and the whole set valid for the FMU, as an
    instance of its slave class takes them when an importer sets them and initializes it
    (:func:`parameter_problem`); a :class:`BuildError` with the FMU's own message otherwise."""
    known = PARAMETERS[model_name]
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise BuildError(f"{model_name} has no parameter(s) {unknown}; its parameters are {sorted(known)}")
    typed = {name: _start_value(model_name, name, known[name], value) for name, value in values.items()}
    problem = parameter_problem(model_name, typed)
    if problem is not None:
        raise BuildError(f"{model_name}: {problem}")
    return typed


def parameter_problem(model_name: str, values: Mapping[str, object]) -> str | None:
    """Why the FMU ``model_name`` would refuse these parameter values, or None: an instance of
    its slave class (in this process, no FMU) is given them as an importer sets them, then
    initialized; its message is the one a run gets (``vehicle parameter m must be > 0, got -1.0``)."""
    slave = _slave_class(model_name)(instance_name="build", resources=None)
    slave.log = lambda *args, **kwargs: None  # the message is raised as well as logged
    setters = {REAL: slave.set_real, BOOLEAN: slave.set_boolean, INTEGER: slave.set_integer,
               STRING: slave.set_string}
    try:
        for name, value in values.items():
            vr = slave._vr[name]
            setters[slave._kinds[vr]]([vr], [value])
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
    except (ValueError, ArithmeticError) as exc:  # FmuCallError, ParameterError: the FMU's refusal
        return str(exc)
    return None


def _slave_class(model_name: str) -> type:
    """The FMI 2.0 slave class of an FMU of the project (its script's, imported as a module of fmu_src)."""
    module = importlib.import_module(f"fmu_src.{ADAPTERS[model_name].script.stem}")
    classes = [c for _, c in inspect.getmembers(module, inspect.isclass)
               if issubclass(c, AdapterCore) and c.__module__ == module.__name__]
    if len(classes) != 1:
        raise BuildError(f"{ADAPTERS[model_name].script} defines {len(classes)} slave classes, not one")
    return classes[0]


def _start_value(model_name: str, name: str, default: object, value: object) -> object:
    """``value`` as a start value of the parameter ``name`` whose default is ``default``: of
    the default's type (a whole float is taken for an Integer), or a :class:`BuildError`."""
    kind = variable_kind(default)
    if kind == REAL and not isinstance(value, bool):
        try:
            return float(value)
        except (TypeError, ValueError):
            pass
    elif kind == BOOLEAN and isinstance(value, bool) or kind == STRING and isinstance(value, str):
        return value
    elif kind == INTEGER and not isinstance(value, bool) and isinstance(value, (int, float)):
        try:
            return typed_value(INTEGER, int(value) if isinstance(value, float) and value.is_integer() else value)
        except ValueError as exc:
            raise BuildError(f"{model_name} parameter {name} {exc}") from None
    expected = {REAL: "a number", BOOLEAN: "a Boolean", INTEGER: "a whole number", STRING: "a string"}[kind]
    raise BuildError(f"{model_name} parameter {name} must be {expected}, got {value!r}")


def build_all(out_dir: Path, start_values: Mapping[str, Mapping[str, object]] | None = None,
              *, fmi_version: int = 2, native_layer: bool = True,
              models: Sequence[str] = SPIRAL_MODELS) -> dict[str, Path]:
    """Build the FMUs ``models`` (default: the plant, controller and reference of the spiral
    system) of one FMI version; returns {model name: path}.

    ``start_values`` maps model names to the parameter defaults to build that FMU with.
    """
    start_values = start_values or {}
    if native_layer:  # without a compiler, say so once for all the FMUs
        reason = unavailable_reason(fmi_version)
        if reason is not None:
            warn_unavailable(reason)
            native_layer = False
    return {name: build_fmu(name, out_dir, start_values.get(name), fmi_version=fmi_version, native_layer=native_layer)
            for name in models}
