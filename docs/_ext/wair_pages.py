"""Pages of the manual written from the code when the build starts, so that they cannot drift.

- ``envs/``: one page per id of ``ENV_IDS`` (:mod:`wair_gym.envs.registration`), from the
  sections of ``WairHuskyEnv``'s class docstring, the observation as ``OBSERVATION`` declares
  it, the reward terms as ``TERM_CFGS`` / ``REWARD_TERMS`` / ``REWARD_VERSIONS`` declare them,
  the arguments as ``WairHuskyConfig``'s fields document them, the spaces of an instance of the
  id and the vector env's docstring.
- ``commands/``: one page per console script of ``[project.scripts]``, from the module's
  ``build_parser()`` (the parser ``--help`` prints) and the ``Flags`` behind it: every flag,
  its default and the values its rule allows (found by asking the rule).
- ``_generated/architecture_layers.md`` (included by ``architecture.md``): the layers of the import-linter contracts in ``pyproject.toml``,
  each folder with its package docstring and its modules' first lines.
- ``_generated/zoo.md`` (included by ``policies.md``): every entry of the policy zoo
  (``policies/<name>/``, :mod:`wair_gym.runs.zoo`), from its ``card.json`` and
  ``evaluation.json``.
- ``results/``: the results pages, from ``docs/results/data/*.json`` (``results/build.py``).

Run as a script (``python docs/_ext/wair_pages.py``) it writes the same files without Sphinx.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import inspect
import json
import re
import sys
import tomllib
import typing
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parents[1]
REPO = DOCS.parent
GENERATED = ("envs", "commands")
"""Folders of DOCS that are written here (and ignored by git)."""

# --- text helpers -------------------------------------------------------------------------------

_ROLE = re.compile(r":(class|func|mod|data|meth|attr|obj|exc):`([^`]+)`")


_CODE = re.compile(r"(``.+?``|`[^`]+`)")


def myst(text: str) -> str:
    """Docstring text (reST roles, Markdown otherwise) as MyST: ``:class:`x``` -> ``{py:class}`x```,
    and a ``<`` outside code an entity (``policy:<run>`` is text, not an HTML tag)."""
    text = _ROLE.sub(lambda m: f"{{py:{m.group(1)}}}`{m.group(2)}`", text)
    parts = _CODE.split(text)
    return "".join(part if i % 2 else part.replace("<", "&lt;") for i, part in enumerate(parts))


def sections(doc: str) -> dict[str, str]:
    """A docstring's ``## Title`` sections by title (the text before the first: key "")."""
    out: dict[str, list[str]] = {"": []}
    current = ""
    for line in doc.splitlines():
        if line.startswith("## "):
            current = line[3:].strip()
            out[current] = []
        else:
            out[current].append(line)
    return {k: "\n".join(v).strip() for k, v in out.items()}


def drop_list_items(text: str) -> str:
    """``text`` without its bullet items (``- ...`` and their indented continuation lines)."""
    kept, in_item = [], False
    for line in text.splitlines():
        if line.startswith("- "):
            in_item = True
            continue
        if in_item and line.startswith("  "):
            continue
        in_item = False
        kept.append(line)
    return "\n".join(kept).strip()


def drop_tables(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if not line.startswith("|")).strip()


def cell(text: object) -> str:
    """Text for one cell of a Markdown table."""
    return myst(" ".join(str(text).split())).replace("|", "\\|")


def table(header: Iterable[str], rows: Iterable[Iterable[object]]) -> str:
    header = list(header)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def code(text: object) -> str:
    t = str(text)
    return f"``{t}``" if "`" in t else f"`{t}`"


def first_paragraph(doc: str | None) -> str:
    return " ".join((doc or "").strip().split("\n\n")[0].split())


def show(value: Any) -> str:
    """A value as the pages show it (a config: its fields that differ from the class's)."""
    from wair_gym.cli.flags import show_value

    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        base = type(value)()
        changed = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)
                   if getattr(value, f.name) != getattr(base, f.name)}
        return f"{type(value).__name__}({', '.join(f'{k}={v!r}' for k, v in changed.items())})"
    if isinstance(value, str):
        return f'"{value}"'
    return show_value(value)


def write(path: Path, text: str) -> None:
    """Write ``text`` unless the file holds it already (keeps Sphinx's incremental builds)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


# --- allowed values, asked of the rules ----------------------------------------------------------

_MUST = re.compile(r"must be (.+?)[,;]? got ")


def _probes(tp: Any) -> list[Any]:
    from wair_gym.cli.flags import _unwrap_optional

    inner, _ = _unwrap_optional(tp)
    origin = typing.get_origin(inner)
    if inner is bool:
        return []
    if inner is float:
        return [1e300, -1e300]
    if inner is int:
        return [2**62, -(2**62)]
    if inner is str:
        return ["\x00not-a-name"]
    if typing.get_origin(inner) is typing.Literal:
        return ["\x00not-a-name"]
    if origin is tuple:
        items = typing.get_args(inner)
        if len(items) == 2 and items[1] is not Ellipsis:
            big = 1e300 if items[0] is float else 2**62
            return [(big, big), (-big, -big)]
        item = items[0]
        if item is float:
            return [(1e300,), (-1e300,)]
        if item is int:
            return [(2**62,), (-(2**62),)]
        if item is str:
            return [("\x00not-a-name",)]
    return []


def allowed(check: Callable[[Any], Any] | None, tp: Any) -> str:
    """What ``check`` accepts, in the words of its own error messages ("" where it says nothing:
    every value of the type)."""
    if check is None:
        return ""
    said: list[str] = []
    for probe in _probes(tp):
        try:
            check(probe)
        except (ValueError, TypeError) as exc:
            m = _MUST.search(str(exc))
            text = m.group(1) if m else ""
            if text and text not in said:
                said.append(text)
        except Exception:
            continue
    if len(said) == 2 and all(s.startswith("in ") or s.startswith("an integer in ") for s in said):
        said = said[:1]
    return "; ".join(said)


def config_checker(cls: type, name: str, base: Any) -> Callable[[Any], Any] | None:
    if base is None:
        return None
    return lambda value: dataclasses.replace(base, **{name: value})


def default_instance(cls: type) -> Any:
    try:
        return cls()
    except Exception:
        return None


# --- environment pages ---------------------------------------------------------------------------


def _obs_rows(n_action: int) -> list[list[object]]:
    from wair_gym.envs.step_kernels import OBSERVATION, observation_layout

    layout = observation_layout(n_action)
    rows = []
    for term in OBSERVATION:
        sl = layout[term.name]
        index = f"{sl.start}" if sl.stop - sl.start == 1 else f"{sl.start}-{sl.stop - 1}"
        noise = f"{term.noise_std:g}" if term.noise_std else "0 (known exactly)"
        rows.append([index, code(term.name), term.doc, term.unit, f"[{term.low:g}, {term.high:g}]",
                     noise])
    return rows


def _reward_rows(version: str) -> list[list[object]]:
    from wair_gym.envs.rewards import REWARD_TERMS, REWARD_VERSIONS, TERM_CFGS

    weights = REWARD_VERSIONS[version]
    rows = []
    for name in REWARD_TERMS:
        w = getattr(weights, name)
        cfg = TERM_CFGS[name]
        rows.append([code(name), "not part of this reward" if w is None else f"{w:g}", cfg.since,
                     cfg.doc])
    return rows


def _argument_rows(id_kwargs: Mapping[str, Any]) -> list[list[object]]:
    from wair_gym.core.field_docs import field_docs
    from wair_gym.envs.config import WairHuskyConfig

    docs = field_docs(WairHuskyConfig)
    hints = typing.get_type_hints(WairHuskyConfig)
    base = WairHuskyConfig(**id_kwargs)
    rows = []
    for f in dataclasses.fields(WairHuskyConfig):
        value = id_kwargs.get(f.name, f.default)
        shown = show(value) + (" (this id's)" if f.name in id_kwargs else "")
        rule = allowed(config_checker(WairHuskyConfig, f.name, base), hints[f.name])
        rows.append([code(f.name), shown, rule, docs.get(f.name, "")])
    return rows


def env_page(env_id: str) -> str:
    import gymnasium as gym

    from wair_gym.envs import config as config_module
    from wair_gym.envs.registration import CONTROL_HZ, ENV_IDS, EPISODE_S, MAX_EPISODE_STEPS
    from wair_gym.envs.vector import WairHuskyVectorEnv
    from wair_gym.envs.wair_husky import WairHuskyEnv

    kwargs = dict(ENV_IDS[env_id])
    env = WairHuskyEnv(**kwargs)
    n_action = env.action_space.shape[0]
    doc = sections(inspect.getdoc(WairHuskyEnv) or "")
    vdoc = sections(inspect.getdoc(WairHuskyVectorEnv) or "")
    version = kwargs.get("reward_version", "v0")
    family = env_id.rsplit("-", 1)[0]
    newest = max((i for i in ENV_IDS if i.rsplit("-", 1)[0] == family),
                 key=lambda i: int(i.rsplit("-v", 1)[1]))
    spec = gym.spec(env_id)
    out = [f"# {env_id}", ""]
    if newest != env_id:
        out += [f":::{{note}}\n{newest} is this environment's newest version; {env_id} is kept "
                f"as it was (Gymnasium warns that it is out of date).\n:::", ""]
    out += [myst(doc[""]), ""]
    out += [table(["", ""], [
        ["Make", code(f'gymnasium.make("{env_id}")')],
        ["Vector env", code(f'gymnasium.make_vec("{env_id}", num_envs=64)')],
        ["Action space", code(repr(env.action_space))],
        ["Observation space", code(f"Box(low, high, {env.observation_space.shape}, float32)")
         + " (bounds below)"],
        ["Body, action, legs", f"{env.body_mode}, {env.action_mode}, {env.leg_mode}"],
        ["Reward version", version],
        ["Control step", f"{env.dt:g} s ({CONTROL_HZ} Hz), {env.frame_skip} physics steps"],
        ["Time limit", f"{spec.max_episode_steps} steps ({EPISODE_S:g} s)"
         if spec.max_episode_steps == MAX_EPISODE_STEPS else f"{spec.max_episode_steps} steps"],
        ["Registered arguments", ", ".join(code(f"{k}={show(v)}") for k, v in kwargs.items())],
    ]), ""]
    env.close()
    out += ["## Description", "", myst(doc["Description"]), ""]
    out += ["## Action Space", "", myst(doc["Action Space"]), "",
            f"This id's action has {n_action} entries.", ""]
    out += ["## Observation Space", "",
            f"{env.observation_space.shape[0]} float32 entries for this id, in this order "
            "(declared once, in {py:data}`~wair_gym.envs.step_kernels.OBSERVATION`); each entry "
            "is clipped to its bounds. The sensor noise is the standard deviation at "
            "`observation_noise_scale` 1 (domain randomisation).", "",
            table(["index", "entry", "meaning", "unit", "bounds", "sensor noise std"],
                  _obs_rows(n_action)), "",
            myst(drop_tables(doc["Observation Space"]).split("\n\n", 1)[-1]), ""]
    out += ["## Rewards", "",
            "reward = the sum of weight x term over the terms with a weight; each weighted term is "
            "reported in `info[\"reward_terms\"]` and they add up exactly to the reward. The "
            f"weights of reward version {version} (this id's), declared with each term "
            "({py:data}`~wair_gym.envs.rewards.TERM_CFGS`, "
            "{py:data}`~wair_gym.envs.rewards.REWARD_VERSIONS`); `reward_weights` replaces any of "
            "them (None removes a term).", "",
            table(["term", "weight", "since version", "what it measures"], _reward_rows(version)),
            "", myst(drop_list_items(doc["Rewards"]).split("\n\n", 1)[-1]), ""]
    for title in ("Starting State", "Episode End", "Info"):
        out += [f"## {title}", "", myst(doc[title]), ""]
    out += ["## Arguments", "", myst(first_paragraph(config_module.__doc__)), "",
            "Every field of {py:class}`~wair_gym.envs.config.WairHuskyConfig`, with this id's "
            "value; \"allowed\" is what the argument's own check accepts (empty: any value of its "
            "type).", "",
            table(["argument", "default", "allowed", "what it does"], _argument_rows(kwargs)), ""]
    reset_doc = inspect.getdoc(WairHuskyEnv._scenario_for_reset) or ""
    out += ["## Reset Options", "",
            f"`env.reset(seed=..., options={{\"slope_deg\": ..., \"mu\": ...}})`: {myst(reset_doc)}",
            ""]
    out += ["## Vector Environment and Autoreset", "", myst(vdoc[""]), ""]
    for title in ("Arguments", "Reset", "Autoreset", "Info"):
        out += [f"### {title}", "", myst(vdoc[title]), ""]
    if "Speed" in doc:
        out += ["## Speed", "", myst(doc["Speed"]), ""]
    out += ["## Version History", "", myst(doc["Version History"]), ""]
    return "\n".join(out)


def env_index() -> str:
    from wair_gym.envs.registration import ENV_IDS
    from wair_gym.envs.wair_husky import WairHuskyEnv

    rows = []
    for env_id, kwargs in ENV_IDS.items():
        env = WairHuskyEnv(**kwargs)
        rows.append([f"[{env_id}]({env_id}.md)", env.body_mode, env.action_mode, env.leg_mode,
                     kwargs.get("reward_version", "v0"), env.action_space.shape[0],
                     env.observation_space.shape[0]])
        env.close()
    out = ["# Environments", "",
           "Every id registered on `import wair_gym` "
           "({py:data}`~wair_gym.envs.registration.ENV_IDS`), each a "
           "{py:class}`~wair_gym.envs.wair_husky.WairHuskyEnv` with the keyword arguments of its "
           "registration and a native vector env "
           "({py:class}`~wair_gym.envs.vector.WairHuskyVectorEnv`). Its page is written from the "
           "class docstring and the declarations of the observation, the reward terms and the "
           "arguments when the manual is built.", "",
           table(["id", "body", "action", "legs", "reward", "action size", "observation size"],
                 rows), "",
           "```{toctree}", ":hidden:", "", *ENV_IDS, "```", ""]
    return "\n".join(out)


# --- command pages -------------------------------------------------------------------------------


def console_scripts() -> dict[str, str]:
    data = tomllib.loads((REPO / "pyproject.toml").read_text())
    return {name: target.split(":")[0] for name, target in data["project"]["scripts"].items()}


def _flags_objects(module: Any) -> list[Any]:
    from wair_gym.cli.flags import Flags

    found: list[Any] = []
    for value in vars(module).values():
        items = value.values() if isinstance(value, Mapping) else (
            value if isinstance(value, list | tuple) else [value])
        found += [v for v in items if isinstance(v, Flags)]
    return found


def _flag_rows(parser: argparse.ArgumentParser, flags_objects: list[Any]) -> list[tuple[str, list]]:
    """(group title, rows) of every argument group of ``parser`` that has flags."""
    from wair_gym.cli.flags import show_value

    by_dest: dict[str, tuple[Any, str]] = {}
    for flags in flags_objects:
        for f in flags.fields():
            by_dest[flags.dest(f.name)] = (flags, f.name)
    bases: dict[int, Any] = {}
    groups = []
    for group in parser._action_groups:
        rows = []
        for action in group._group_actions:
            if not action.option_strings or isinstance(action, argparse._HelpAction):
                continue
            spell = ", ".join(code(s) for s in action.option_strings)
            metavar = action.metavar
            if isinstance(metavar, tuple):
                metavar = " ".join(metavar)
            if metavar is None and action.nargs != 0 and action.choices is None:
                metavar = action.dest.upper()
            if action.choices is not None and metavar is None:
                metavar = "{" + ",".join(map(str, action.choices)) + "}"
            value = code(metavar) if metavar and action.nargs != 0 else "(switch)"
            help_text = action.help or ""
            m = re.search(r"\s*\((default: (.*)|required)\)\s*$", help_text, flags=re.S)
            rule = ""
            if action.dest in by_dest:
                flags, name = by_dest[action.dest]
                default = flags.default(name)
                shown = "required" if default is dataclasses.MISSING else show_value(default)
                tp = typing.get_type_hints(flags.cls)[name]
                check = flags.rule(name)
                if check is not None:
                    flag = flags.flag(name)
                    rule = allowed(lambda v, c=check, fl=flag: c(fl, v), tp)
                else:
                    if id(flags.cls) not in bases:
                        bases[id(flags.cls)] = default_instance(flags.cls)
                    rule = allowed(config_checker(flags.cls, name, bases[id(flags.cls)]), tp)
            elif m:
                shown = "required" if m.group(1) == "required" else " ".join(m.group(2).split())
            elif action.required:
                shown = "required"
            elif action.nargs == 0:
                shown = "off" if not action.default else "on"
            else:
                shown = "none" if action.default in (None, argparse.SUPPRESS) else show_value(
                    action.default)
            if m:
                help_text = help_text[:m.start()]
            help_text = help_text.replace("%%", "%")
            if action.choices is not None and not rule:
                rule = "one of " + ", ".join(map(str, action.choices))
            rows.append([spell, value, code(shown) if shown not in ("required", "") else shown,
                         rule, help_text])
        if rows:
            groups.append((group.title or "options", rows))
    return groups


def _parser_section(parser: argparse.ArgumentParser, flags_objects: list[Any], level: str) -> list[str]:
    """The usage line, then every flag of every group as a definition: its spellings and value,
    what it does, its default and the values it allows."""
    out = ["```text", parser.format_usage().strip(), "```", ""]
    for title, rows in _flag_rows(parser, flags_objects):
        out += [f"{level} {title[0].upper() + title[1:]}", ""]
        for spell, value, shown, rule, help_text in rows:
            term = spell + ("" if value == "(switch)" else f" {value}")
            facts = [f"default {shown}" if shown else "", f"allowed: {rule}" if rule else ""]
            said = "; ".join(f for f in facts if f)
            text = " ".join(myst(help_text).split())
            text = (text[0].upper() + text[1:]) if text else ""
            out += [term, f": {text}" + (f" ({said})" if said else ""), ""]
    return out


def command_page(name: str, module_name: str) -> str:
    module = importlib.import_module(module_name)
    parser = module.build_parser()
    flags_objects = _flags_objects(module)
    doc = inspect.getdoc(module) or ""
    out = [f"# {name}", "", f"`{name}` runs `{module_name}.main` ({{py:mod}}`{module_name}`); "
           "this page is written from the parser of its `--help` when the manual is built.", ""]
    out += ["## Description", "", myst(doc), ""]
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    out += ["## Usage", ""]
    out += _parser_section(parser, flags_objects, "###")
    for sub in subs:
        for sub_name, sub_parser in sub.choices.items():
            out += [f"## {name} {sub_name}", "", cell(sub_parser.description or ""), ""]
            out += _parser_section(sub_parser, flags_objects, "###")
    return "\n".join(out)


def command_index() -> str:
    scripts = console_scripts()
    rows = []
    for name, module_name in scripts.items():
        module = importlib.import_module(module_name)
        rows.append([f"[{name}]({name}.md)", first_paragraph(module.build_parser().description)])
    return "\n".join(["# Commands", "",
                      "Every console command of `[project.scripts]` in `pyproject.toml`. Each "
                      "field of a command's configuration dataclass is a flag named like the "
                      "field ({py:mod}`wair_gym.cli.flags`): `slope_deg` is `--slope-deg`, "
                      "`ppo.n_steps` is `--ppo-n-steps`; `none` stands for an unset value, "
                      "`--x/--no-x` for a switch, and `--env-kwargs` takes a JSON object. A bad "
                      "value is refused with exit status 2 and one line naming the flag, before "
                      "any work.", "",
                      table(["command", "what it does"], rows), "",
                      "```{toctree}", ":hidden:", "", *scripts, "```", ""])


# --- architecture --------------------------------------------------------------------------------


def architecture_layers() -> str:
    data = tomllib.loads((REPO / "pyproject.toml").read_text())
    contracts = data["tool"]["importlinter"]["contracts"]
    layers = next(c for c in contracts if c["type"] == "layers")
    rows = []
    for depth, layer in enumerate(layers["layers"], start=1):
        for folder in (p.strip() for p in layer.split("|")):
            package = importlib.import_module(f"wair_gym.{folder}")
            path = REPO / "wair_gym" / folder
            modules = []
            for f in sorted(path.glob("*.py")):
                if f.name == "__init__.py":
                    continue
                mod = importlib.import_module(f"wair_gym.{folder}.{f.stem}")
                first = first_paragraph(mod.__doc__).split(". ")[0].rstrip(".")
                modules.append(f"{code(f.stem)}: {first}")
            rows.append([depth, code(f"wair_gym/{folder}/"), first_paragraph(package.__doc__),
                         "; ".join(modules)])
    others = [c["name"] for c in contracts if c is not layers]
    return "\n".join([
        table(["layer (1: top)", "folder", "what it is", "its modules"], rows), "",
        f"Contract: *{layers['name']}*; folders on one row of the contract (joined by `|`) are "
        "siblings that do not import each other"
        + (". The layer list is exhaustive: a new folder must be placed in it" if
           layers.get("exhaustive") else "") + ".",
        "", *[f"Further contract: *{name}*." for name in others], ""])


# --- the policy zoo ------------------------------------------------------------------------------


def zoo_entries(root: Path | None = None) -> str:
    """A section per entry of the policy zoo: what it is, the command that trained it, and its
    evaluation beside the baselines' on the same episodes (the means of ``evaluation.json``)."""
    from wair_gym.evaluation.comparison import COLUMNS
    from wair_gym.runs import zoo

    base = REPO / zoo.ZOO_FOLDER if root is None else root
    names = zoo.available(base)
    if not names:
        return "The zoo has no entry.\n"
    parts = []
    for name in names:
        card, evaluation = zoo.card(name, base), zoo.evaluation(name, base)
        policy = evaluation["policy"]
        size = sum((base / name / f).stat().st_size for f in zoo.ENTRY_FILES)
        rows = []
        for scenario, by_controller in evaluation["metrics"].items():
            episodes = int(by_controller[policy]["episodes"]["count"])
            for controller in (*evaluation["baselines"], policy):
                summary = by_controller[controller]
                rows.append([f"{scenario} ({episodes})",
                             f"**{name}**" if controller == policy else controller,
                             *(fmt.format(summary[m]["mean"]) for m, _, fmt in COLUMNS)])
        parts += [
            f"### {name}", "", card["description"], "",
            f"Environment {code(card['env_id'])} with "
            f"{code(json.dumps(card['env_kwargs'], sort_keys=True))}; an MLP of "
            f"{' x '.join(str(w) for w in card['net_arch'])} ({card['activation']}); "
            f"`policies/{name}/`, {size / 1000:.0f} kB. Trained by {code(card['command'])} "
            f"(seed {card['seed']}, commit `{card['commit'][:10]}`).", "",
            f"Its evaluation in that run (the row {code(policy)} of `evaluation.json`), beside "
            "the baselines on the same seeded episodes; means over the episodes:", "",
            table(["scenario (episodes)", "controller", *(h for _, h, _ in COLUMNS)], rows), "",
        ]
    return "\n".join(parts)


# --- the build -----------------------------------------------------------------------------------


def generate(docs: Path = DOCS) -> None:
    from wair_gym.envs.registration import ENV_IDS

    for env_id in ENV_IDS:
        write(docs / "envs" / f"{env_id}.md", env_page(env_id))
    write(docs / "envs" / "index.md", env_index())
    for name, module_name in console_scripts().items():
        write(docs / "commands" / f"{name}.md", command_page(name, module_name))
    write(docs / "commands" / "index.md", command_index())
    write(docs / "_generated" / "architecture_layers.md", architecture_layers())
    write(docs / "_generated" / "zoo.md", zoo_entries())
    results_build().write_pages(docs / "results")


def results_build() -> Any:
    """``docs/results/build.py`` as a module (by path: the name ``build`` is a PyPI package's)."""
    import importlib.util

    name = "wair_docs_results_build"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, DOCS / "results" / "build.py")
        module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
        sys.modules[name] = module
        spec.loader.exec_module(module)  # type: ignore[union-attr]
    return sys.modules[name]


def _on_builder_inited(app: Any) -> None:
    generate(Path(app.srcdir))


# --- docstrings in the API reference -------------------------------------------------------------

MANUAL_CLASSES = {
    "wair_gym.envs.wair_husky.WairHuskyEnv": "envs/index",
    "wair_gym.envs.vector.WairHuskyVectorEnv": "envs/index",
}
"""Classes whose docstring is a manual in Markdown: the environment pages show it."""

_IGNORED = ("Unknown interpreted text role", "No role entry", "Unknown directive type",
            "No directive entry", 'Unknown target name', "Duplicate explicit target name")


def rst_problems(text: str) -> list[str]:
    """What docutils says of ``text`` as reST (Sphinx's own roles and directives aside)."""
    from docutils import nodes
    from docutils.frontend import get_default_settings
    from docutils.parsers.rst import Parser
    from docutils.utils import new_document

    if re.search(r"\|[^|\s][^|]*\|", text):
        return ["|x| reads as a substitution in reST"]
    settings = get_default_settings(Parser)
    settings.report_level = 5
    settings.halt_level = 5
    settings.warning_stream = False
    doc = new_document("<docstring>", settings)
    # Roles do not change the structure; Sphinx's need its environment, so they become literals.
    plain = re.sub(r":[a-z:]+:`([^`]*)`", r"``\1``", text)
    try:
        Parser().parse(plain, doc)
    except Exception as exc:  # whatever docutils cannot take is shown as written
        return [str(exc)]
    return [m.astext() for m in doc.findall(nodes.system_message)
            if m["level"] >= 2 and not any(s in m.astext() for s in _IGNORED)]


def _process_docstring(app: Any, what: str, name: str, obj: Any, options: Any,
                       lines: list[str]) -> None:
    """Keep a docstring that is valid reST; show one written in Markdown or plain text as it is
    written (a literal block), so that the API reference builds without warnings whatever
    style a docstring uses."""
    if name in MANUAL_CLASSES:
        lines[:] = [f"Its docstring is the environments' manual: :doc:`/{MANUAL_CLASSES[name]}` "
                    "shows it, section by section, for every id.", ""]
        return
    if not lines or not rst_problems("\n".join(lines)):
        return
    lines[:] = ["::", "", *["    " + line if line else "" for line in lines], ""]


def setup(app: Any) -> dict[str, Any]:
    app.connect("builder-inited", _on_builder_inited)
    app.connect("autodoc-process-docstring", _process_docstring)
    return {"parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    sys.path.insert(0, str(REPO))
    generate()
    print(json.dumps(sorted(str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md")), indent=0))
