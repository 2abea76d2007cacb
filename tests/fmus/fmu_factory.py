"""Build the test FMUs with pythonfmu (and the project's native FMI layer) and post-process
their modelDescription.xml.

pythonfmu 0.7.0 writes neither units nor output dependencies; ``declare`` adds them (and can
remove start values to make an invalid FMU), the way a project build step would.
"""

from __future__ import annotations

import zipfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from lxml import etree
from pythonfmu.builder import FmuBuilder

from cosim.build.native_layer import install_layer

SOURCES = Path(__file__).parent


def build(script: str, out_dir: Path, project_files: Iterable[Path] = (), *, native_layer: bool = True) -> Path:
    """Build ``tests/fmus/<script>`` (or a script path) into ``out_dir``, with the project's
    native FMI layer in place of pythonfmu's binary (``native_layer=False`` keeps pythonfmu's)."""
    path = Path(script) if Path(script).is_absolute() else SOURCES / script
    fmu = Path(FmuBuilder.build_FMU(path, dest=out_dir, project_files=list(project_files)))
    if native_layer:
        install_layer(fmu)
    return fmu


def declare(fmu: Path, out: Path, *, dependencies: Mapping[str, Sequence[str]] | None = None,
            units: Mapping[str, str] | None = None, drop_start: Sequence[str] = ()) -> Path:
    """A copy of ``fmu`` at ``out`` with output dependencies, units or missing start values."""
    with zipfile.ZipFile(fmu) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    root = etree.fromstring(members["modelDescription.xml"])
    variables = root.findall("ModelVariables/ScalarVariable")
    index = {v.get("name"): str(i) for i, v in enumerate(variables, start=1)}
    by_name = {v.get("name"): v for v in variables}
    for unknown in root.findall("ModelStructure/Outputs/Unknown"):
        name = variables[int(unknown.get("index")) - 1].get("name")
        if dependencies is not None and name in dependencies:
            unknown.set("dependencies", " ".join(index[d] for d in dependencies[name]))
    for name, unit in (units or {}).items():
        by_name[name][0].set("unit", unit)
    if units:
        definitions = etree.Element("UnitDefinitions")
        for unit in sorted(set(units.values())):
            etree.SubElement(definitions, "Unit", name=unit)
        root.find("CoSimulation").addnext(definitions)  # the order FMI 2.0 prescribes
    for name in drop_start:
        del by_name[name][0].attrib["start"]
    members["modelDescription.xml"] = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return out
