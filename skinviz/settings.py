"""``name=value`` overrides of a project (the command line's ``--set``, a sweep's ``set`` and axes):
parsing the value and finding the parameter's section. Front-end free, so that sweeps need not
import the command line."""
from __future__ import annotations

import dataclasses
import json
from typing import Any, Iterable

from skinviz.numbers import loads_json
from skinviz.params import PROJECT_SECTIONS, ParameterError
from skinviz.project import Project

SECTIONS = PROJECT_SECTIONS


def parse_value(text: str) -> Any:
    """``1.5`` -> float, ``true`` -> bool, ``0,1,0`` -> tuple, anything else -> str."""
    if "," in text:
        return tuple(parse_value(t) for t in text.split(","))
    try:
        return loads_json(text)
    except json.JSONDecodeError:
        return text
    except RecursionError:
        raise ParameterError(f"--set value {text[:40]!r}...: nested too deeply") from None


def apply_settings(project: Project, settings: list[str]) -> Project:
    """Apply ``name=value`` settings; ``name`` is ``section.field`` or a field name unique to one
    section (``scale``, ``resolution``, ``method``, ``melanin`` ...)."""
    values = []
    for item in settings:
        if "=" not in item:
            raise ParameterError(f"--set {item!r}: expected name=value, e.g. --set scale=1.2")
        name, value = item.split("=", 1)
        values.append((name, parse_value(value.strip()), item))
    return apply_values(project, values)


def apply_values(project: Project, values: Iterable[tuple[str, Any, str]], what: str = "--set") -> Project:
    """Apply ``(name, value, item)`` triples: ``name`` as in :func:`apply_settings`, ``value`` the
    parameter's value (validated by its section), ``item`` the words an error quotes after
    ``what``. The one path of ``--set``, a sweep's settings and :func:`skinviz.open`'s keywords."""
    changes: dict[str, dict[str, Any]] = {s: {} for s in SECTIONS}
    for name, value, item in values:
        section, key = parameter_key(project, name, item, what)
        changes[section][key] = value
    updated = {s: getattr(project, s).replace(**c) for s, c in changes.items() if c}
    return dataclasses.replace(project, **updated)


def with_units(project: Project, units: str, what: str = "--units") -> Project:
    """``project`` with its mesh file's length units set (:data:`~skinviz.params.MESH_UNITS`); a
    bundled part is in millimetres and takes none."""
    if project.part is not None:
        raise ParameterError(f"{what} {units}: the bundled part {project.part!r} is in millimetres; {what}"
                             " applies to mesh files and projects that name one")
    return dataclasses.replace(project, mesh=project.mesh.replace(units=units))


def parameter_key(project: Project, name: str, item: str | None = None, what: str = "--set") -> tuple[str, str]:
    """``(section, field)`` of the parameter ``name`` (``section.field`` or a field name unique to
    one section); the :class:`ParameterError` if there is none reads ``<what> <item>: ...`` (``item``
    defaults to ``name``). An unknown field of a named section is left to the section's ``replace``,
    which lists the known ones."""
    item = name if item is None else item
    name = name.strip()
    if "." in name:
        section, key = name.split(".", 1)
        if section not in SECTIONS:
            raise ParameterError(f"{what} {item!r}: unknown section {section!r}; sections: {', '.join(SECTIONS)}")
        return section, key
    owners = [s for s in SECTIONS if key_in(getattr(project, s), name)]
    if not owners:
        raise ParameterError(f"{what} {item!r}: no parameter named {name!r}; see `skinviz params`")
    if len(owners) > 1:
        raise ParameterError(f"{what} {item!r}: {name!r} is ambiguous; write one of "
                             + ", ".join(f"{s}.{name}" for s in owners))
    return owners[0], name


def key_in(params, name: str) -> bool:
    return name in {f.name for f in dataclasses.fields(params)}
