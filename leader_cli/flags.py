"""Command-line options made from the fields of the config dataclasses.

A default lives in its dataclass; an option takes its type and default from
the field it sets, and its help text can name that default, so the command
line never repeats a number.
"""

from __future__ import annotations

import argparse
import dataclasses

_TYPES = {"int": int, "float": float, "str": str, "bool": bool}
# A field of this type is one comma-separated option (``--planners uniform,ttc``).
_COMMA_LIST = "tuple[str, ...]"
DEFAULT = "{default}"
"""Where a help text shows the field's default."""


def _field(config, name: str) -> dataclasses.Field:
    for f in dataclasses.fields(config):
        if f.name == name:
            return f
    raise ValueError(f"{getattr(config, '__name__', type(config).__name__)} has no field {name!r}")


def field_default(config, name: str):
    """The default of field ``name``: the value on an instance ``config``, else the field's default.

    A comma-list field (``tuple[str, ...]``) gives its option's form, the comma-joined string.
    """
    f = _field(config, name)
    if not isinstance(config, type):
        value = getattr(config, name)
    elif f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        raise ValueError(f"{config.__name__}.{name} has no default")
    return ",".join(value) if _type_name(f) == _COMMA_LIST else value


def _type_name(f: dataclasses.Field) -> str:
    text = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    kinds = [part.strip() for part in text.split("|") if part.strip() != "None"]
    return kinds[0] if len(kinds) == 1 else text


def add_field(parser, config, name: str, help: str, *, flag: str | None = None, suppress: bool = False,
              **kwargs) -> argparse.Action:
    """Add the option that sets field ``name`` of ``config`` to ``parser`` (a parser or an argument group).

    Args:
        config: a dataclass, or an instance of one whose values are the defaults.
        name: the field.
        help: the help text; ``{default}`` in it becomes the field's default.
        flag: the option (default ``--`` and the field's name with dashes); the parsed
            value goes to the attribute argparse derives from it.
        suppress: no attribute at all unless the option is given (so that only what
            was typed overrides a saved config).
        kwargs: passed on to ``add_argument`` (``default=None`` keeps "not given" apart
            from the default, which the help text still shows).

    Raises:
        ValueError: ``config`` has no such field.
        TypeError: the field's type has no option form (int, float, str, bool, their
            ``| None`` variants, and ``tuple[str, ...]`` as a comma-separated string).
    """
    f = _field(config, name)
    default = field_default(config, name)
    kind = _type_name(f)
    if kind == _COMMA_LIST:
        kind = "str"
    if kind not in _TYPES:
        raise TypeError(f"{name}: no command-line option for a field of type {f.type!r}")
    options = dict(help=help.replace(DEFAULT, str(default)), default=default)
    if kind == "bool":
        # A switch that is on by default is turned off by its --no- form.
        options["action"] = argparse.BooleanOptionalAction if default is True else "store_true"
    else:
        options["type"] = _TYPES[kind]
    if suppress:
        options["default"] = argparse.SUPPRESS
    options.update(kwargs)
    return parser.add_argument(flag or "--" + name.replace("_", "-"), **options)


def add_fields(parser, config, *, suppress: bool = False) -> None:
    """One option per field of ``config``, each with its field's ``metadata["help"]`` and its default shown."""
    for f in dataclasses.fields(config):
        add_field(parser, config, f.name, f"{f.metadata['help']} (default: {DEFAULT})", suppress=suppress)
