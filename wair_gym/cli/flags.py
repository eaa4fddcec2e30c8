"""One command-line convention for every ``wair-*`` command, derived from its config dataclass.

A :class:`Flags` describes how one frozen, typed, field-documented config dataclass appears on a
command line:

- every field is a flag named like the field (``slope_deg`` -> ``--slope-deg``; a section's
  fields carry its prefix, ``ppo.n_steps`` -> ``--ppo-n-steps``), with the spellings commands
  had before kept as aliases (``--ppo-timesteps``, ``--env``, ``--out``, ``--experts``);
- the help of a flag is the field's docstring (:mod:`wair_gym.core.field_docs`, reST and Markdown
  backticks removed) followed by ``(default: X)``;
- the type decides the parsing: ``bool`` is ``--x/--no-x``, ``int``/``float``/``str`` one value,
  ``X | None`` also takes ``none``, ``tuple[X, ...]`` several values, ``tuple[float, float]``
  two, ``dict`` a JSON object, a ``Literal`` its names;
- the values are checked by the config's own rules (a ``_RULES``/``RULES`` table, or its
  ``__post_init__``), and an error names the flag, so a bad value is one line naming it and
  what is allowed, before any work;
- :meth:`Flags.argv` is the inverse: a config (or some of its fields) as the argument list that
  parses back to it, which is how the pipeline builds its stages' command lines.

Flags that are no config field (``--quiet``) are added with :func:`add_flag`, which formats
their help the same way; ``--overwrite``, the one way every command is told to replace what it
would otherwise refuse to, is added by :func:`add_overwrite_flag`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import types
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from wair_gym.core.field_docs import field_docs

NONE_WORDS = ("none", "null")
"""What a command line writes for None."""


def plain_text(text: str) -> str:
    """Docstring text as --help shows it: ``:func:`x``` and ````x```` become ``x``."""
    return re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", text).replace("`", "")


def command_summary(doc: str | None) -> str:
    """A script's module docstring as its --help description: the first paragraph, plain text
    (its first line alone would stop mid-sentence where the paragraph wraps)."""
    if not doc or not doc.strip():
        raise ValueError("command_summary: the module has no docstring to describe it")
    return plain_text(doc.strip().split("\n\n")[0])


def plain_help(text: str) -> str:
    """:func:`plain_text` with ``%`` escaped, for a flag's help (argparse formats it)."""
    return plain_text(text).replace("%", "%%")


def show_value(value: Any) -> str:
    """A value as a command line spells it (also how a default is shown)."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, Mapping):
        return json.dumps(dict(value), sort_keys=True)
    if isinstance(value, tuple | list):
        return " ".join(show_value(v) for v in value) if value else "(empty)"
    return str(value)


def with_default(text: str, default: Any) -> str:
    """``text (default: X)``, escaped for argparse."""
    shown = default if isinstance(default, str) else show_value(default)
    return plain_help(f"{text} (default: {shown})")


def add_flag(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    *names: str,
    help: str,
    default: Any,
    **kwargs: Any,
) -> argparse.Action:
    """A flag that is no config field (``--quiet``), its help formatted like the fields'."""
    shown = "off" if kwargs.get("action") == "store_true" else default
    return parser.add_argument(*names, default=default, help=with_default(help, shown), **kwargs)


OVERWRITE_HELP = ("replace existing files this command did not write, or wrote with other "
                  "settings (otherwise refused, naming the file)")


def add_overwrite_flag(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup, what: str = ""
) -> argparse.Action:
    """The ``--overwrite`` flag (:data:`~wair_gym.runs.output_dir.OVERWRITE_FLAG`) with the
    same help in every command; ``what`` says what it replaces in this one."""
    from wair_gym.runs.output_dir import OVERWRITE_FLAG

    return add_flag(parser, OVERWRITE_FLAG, action="store_true", default=False,
                    help=OVERWRITE_HELP + (f": {what}" if what else ""))


def _none_or(inner: Callable[[str], Any]) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        return None if text.lower() in NONE_WORDS else inner(text)

    parse.__name__ = getattr(inner, "__name__", "value")  # argparse names the type in errors
    return parse


class _PairOrNone(argparse.Action):
    """Two numbers, or a lone ``none`` for None (the field's rule checks the numbers)."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        if len(values) == 1 and values[0].lower() in NONE_WORDS:
            setattr(namespace, self.dest, None)
            return
        try:  # a count other than two is left to the field's rule, which names the flag
            setattr(namespace, self.dest, [float(v) for v in values])
        except ValueError:
            parser.error(f"argument {option_string}: expected two numbers or none, got {values}")


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    args = typing.get_args(tp)
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return (rest[0] if len(rest) == 1 else typing.Union[tuple(rest)]), True  # noqa: UP007
    return tp, False


_METAVARS: dict[Any, str] = {int: "N", float: "X", str: "TEXT"}


@dataclass(frozen=True)
class Flags:
    """How the fields of one config dataclass appear on a command line (see the module)."""

    cls: type
    """The frozen config dataclass."""
    prefix: str = ""
    """Section prefix: ``ppo`` gives ``--ppo-<field>`` (empty: ``--<field>``)."""
    names: Mapping[str, str] = field(default_factory=dict)
    """Flag of a field where it is not the derived one (e.g. ``env_id`` -> ``--env``)."""
    aliases: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """Further spellings of a field's flag (kept from earlier releases)."""
    skip: frozenset[str] = frozenset()
    """Fields that are no flag (set by the command itself)."""
    defaults: Mapping[str, Any] = field(default_factory=dict)
    """Defaults of the command line where they differ from the dataclass's."""
    choices: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """Allowed names of a str field, shown in --help (the config's rule checks them)."""
    rules: Mapping[str, Callable[[str, Any], Any]] = field(default_factory=dict)
    """Rules checked on a flag's value under the flag's name, besides the config's own table."""
    metavars: Mapping[str, str] = field(default_factory=dict)
    """Placeholders in --help where the type's is not telling (``DIR``, ``PATH``)."""
    help_extra: Mapping[str, str] = field(default_factory=dict)
    """Text appended to a field's docstring in --help."""
    title: str | None = None
    """Title of the argument group in --help (None: the command's own options)."""

    # --- names ------------------------------------------------------------------------------
    def fields(self) -> list[dataclasses.Field[Any]]:
        """The config's fields that are flags, in their order."""
        return [f for f in dataclasses.fields(self.cls) if f.name not in self.skip]

    def flag(self, name: str) -> str:
        """The (first) flag of field ``name``."""
        if name in self.names:
            return self.names[name]
        stem = name.replace("_", "-")
        return f"--{self.prefix}-{stem}" if self.prefix else f"--{stem}"

    def spellings(self, name: str) -> tuple[str, ...]:
        """Every flag of field ``name``: the first, then the aliases."""
        derived = f"--{self.prefix + '-' if self.prefix else ''}{name.replace('_', '-')}"
        out = [self.flag(name), *self.aliases.get(name, ())]
        if derived not in out:
            out.append(derived)  # the field's own name always works
        return tuple(dict.fromkeys(out))

    def dest(self, name: str) -> str:
        return f"{self.prefix}__{name}"

    def default(self, name: str) -> Any:
        """The command line's default of field ``name``."""
        if name in self.defaults:
            return self.defaults[name]
        f = next(f for f in dataclasses.fields(self.cls) if f.name == name)
        if f.default is not dataclasses.MISSING:
            return f.default
        if f.default_factory is not dataclasses.MISSING:
            return f.default_factory()
        return dataclasses.MISSING

    def rule(self, name: str) -> Callable[[str, Any], Any] | None:
        if name in self.rules:
            return self.rules[name]
        table = getattr(self.cls, "_RULES", None) or getattr(self.cls, "RULES", None)
        return table.get(name) if isinstance(table, Mapping) else None

    # --- parser -----------------------------------------------------------------------------
    def add_to(self, parser: argparse.ArgumentParser) -> None:
        """Add a flag for every field (in a group when the section has a title)."""
        target: Any = parser.add_argument_group(self.title) if self.title else parser
        hints = typing.get_type_hints(self.cls)
        docs = field_docs(self.cls)
        for f in self.fields():
            default = self.default(f.name)
            doc = docs.get(f.name, "") + self.help_extra.get(f.name, "")
            kwargs: dict[str, Any] = {"dest": self.dest(f.name), "default": argparse.SUPPRESS}
            if default is dataclasses.MISSING:
                kwargs["required"] = True
                kwargs["help"] = plain_help(f"{doc} (required)")
            else:
                kwargs["help"] = with_default(doc, default)
            kwargs.update(self._parsing(f.name, hints[f.name]))
            target.add_argument(*self.spellings(f.name), **kwargs)

    def _parsing(self, name: str, tp: Any) -> dict[str, Any]:
        inner, optional = _unwrap_optional(tp)
        metavar = self.metavars.get(name)
        choices = self.choices.get(name)
        if typing.get_origin(inner) is typing.Literal:
            choices = tuple(map(str, typing.get_args(inner)))
            inner = str
        if inner is bool:
            return {"action": argparse.BooleanOptionalAction}
        if typing.get_origin(inner) in (dict, Mapping) or inner is dict:
            return {"metavar": metavar or "JSON"}  # the rule parses and checks the JSON
        if typing.get_origin(inner) is tuple:
            items = typing.get_args(inner)
            if len(items) == 2 and items[1] is not Ellipsis:
                if optional:
                    return {"nargs": "+", "action": _PairOrNone,
                            "metavar": metavar or "LOW HIGH|none"}
                return {"nargs": 2, "type": items[0], "metavar": ("LOW", "HIGH")}
            item = items[0]
            names = choices or self.choices.get(name)
            shown = "{" + ",".join(names) + "}" if names else _METAVARS.get(item, "VALUE")
            # A list of names may be empty (no reference controllers); a list of sizes may not.
            return {"nargs": "*" if item is str else "+", "type": item,
                    "metavar": metavar or ("NAME" if item is str and not names else shown)}
        conv = inner if inner in (int, float, str) else str
        shown = "{" + ",".join(choices) + "}" if choices else _METAVARS[conv]
        if optional:
            return {"type": _none_or(conv), "metavar": metavar or f"{shown}|none"}
        return {"type": conv, "metavar": metavar or shown}

    # --- back to the config ---------------------------------------------------------------------
    def given(self, args: argparse.Namespace) -> dict[str, Any]:
        """The fields set on the command line, each checked by its rule under its flag's name
        (lists made tuples); ValueError naming the flag."""
        hints = typing.get_type_hints(self.cls)
        out: dict[str, Any] = {}
        for f in self.fields():
            dest = self.dest(f.name)
            if not hasattr(args, dest):
                continue
            value = getattr(args, dest)
            if isinstance(value, list):
                value = tuple(value)
            inner, _ = _unwrap_optional(hints[f.name])
            rule = self.rule(f.name)
            if rule is None and (typing.get_origin(inner) in (dict, Mapping) or inner is dict):
                from wair_gym.core.quantities import env_kwargs_rule

                rule = env_kwargs_rule
            if rule is not None:
                value = rule(self.flag(f.name), value)
            out[f.name] = value
        return out

    def values(self, args: argparse.Namespace) -> dict[str, Any]:
        """Every flag field's value: the command line's default unless given."""
        out = {f.name: self.default(f.name) for f in self.fields()}
        out.update(self.given(args))
        return {k: v for k, v in out.items() if v is not dataclasses.MISSING}

    def build(self, args: argparse.Namespace, **fixed: Any) -> Any:
        """The config of the parsed ``args`` (``fixed``: fields the command sets itself); a bad
        value is a ValueError naming its flag."""
        values = {**self.values(args), **fixed}
        try:
            return self.cls(**values)
        except ValueError as exc:
            raise ValueError(self.name_flags(str(exc))) from exc

    def name_flags(self, message: str) -> str:
        """Say the flag, not the field: ``slope_deg must ...`` -> ``--slope-deg must ...``."""
        dotted = f"{self.prefix}." if self.prefix else ""
        for f in sorted(self.fields(), key=lambda f: -len(f.name)):
            for name in (dotted + f.name, f.name):
                if message.startswith(name) and message[len(name):len(name) + 1] in (" ", "["):
                    return self.flag(f.name) + message[len(name):]
        return message

    # --- the inverse --------------------------------------------------------------------------
    def argv(self, values: Mapping[str, Any] | Any) -> list[str]:
        """The arguments that parse back to ``values``: a config, or a mapping of some fields."""
        if dataclasses.is_dataclass(values) and not isinstance(values, type):
            values = {f.name: getattr(values, f.name) for f in self.fields()}
        out: list[str] = []
        for name, value in values.items():
            out += argv_tokens(self.flag(name), value)
        return out


def argv_tokens(flag: str, value: Any) -> list[str]:
    """One flag and its value as command-line words (bool: ``--x``/``--no-x``; float: its repr,
    which parses back to the same float)."""
    if isinstance(value, bool):
        return [flag] if value else ["--no-" + flag[2:]]
    if value is None:
        return [flag, "none"]
    if isinstance(value, Mapping):
        return [flag, json.dumps(dict(value), sort_keys=True)]
    if isinstance(value, tuple | list):
        return [flag, *(repr(v) if isinstance(v, float) else str(v) for v in value)]
    if isinstance(value, float):
        return [flag, repr(value)]
    return [flag, str(value)]


def add_all(parser: argparse.ArgumentParser, groups: Iterable[Flags]) -> None:
    for g in groups:
        g.add_to(parser)


def parser_flags(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """The optional arguments of ``parser`` (not --help), for checks of its help text."""
    return [a for a in parser._actions
            if a.option_strings and not isinstance(a, argparse._HelpAction)]


EXIT_BAD_INPUT = 2
"""Exit status of a refused command line (argparse's own)."""


def report(prog: str, message: str) -> int:
    """Print the one-line ``prog: error: message`` (argparse's form) and return the exit
    status of bad input, for a ``main`` that returns its status."""
    import sys

    print(f"{prog}: error: {' '.join(message.split())}", file=sys.stderr)
    return EXIT_BAD_INPUT


def fail(parser: argparse.ArgumentParser, message: str) -> typing.NoReturn:
    """Exit with status 2 and the one-line error of :func:`report`."""
    raise SystemExit(report(parser.prog, message))


def check_seeds(name: str, seeds: Sequence[Any]) -> tuple[int, ...]:
    """Several seeds, each checked by the seed rule."""
    from wair_gym.core.quantities import seed_rule

    return tuple(seed_rule(name, s) for s in seeds)
