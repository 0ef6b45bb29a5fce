"""Language prompts for LAMP pretraining: the paper's six prompt styles and user prompt sets.

The data lives in plain-text files under ``data/`` (one entry a line, ``#`` comments) so it can be
read and edited without touching code:

- ``relevant_verbs.txt``, ``irrelevant_verbs.txt``: the paper's 40 + 40 verb structures, each with
  a ``[NOUN]`` slot (appendix table "Verb Structures").
- ``shakespeare.txt``: the 40 Hamlet snippets of prompt style 6.
- ``synonyms/<class>.txt``: synonym nouns per object class; "bag" starts with the paper's list,
  the other classes' lists were written for this project (the paper omits them).
- ``random_nouns/<class>.txt``: optional override of a class's random nouns ("bag" has the
  paper's list); otherwise a class's random nouns are the other classes' synonyms.

How a sentence is built (styles 1-5): the template's ``[NOUN]`` is replaced by the noun as written
(nouns keep their own case, e.g. "DJ headphones"), the first letter is upper-cased, and a full
stop is added unless the sentence already ends in ``.``, ``!`` or ``?`` -- the paper's verb
structures carry no punctuation, its style templates end in one. So style 2 gives e.g.
"Lift the satchel with your hands." and style 4 "The tote bag is shaken.". Style 6 snippets are
returned verbatim: they carry their own punctuation (some end in a comma, as printed).
"""

from __future__ import annotations

import codecs
import os
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np

from lamp_envs.checks import check_choice

NOUN_SLOT = "[NOUN]"

# The paper's templates, worded as in its "Language Prompting" ablation. In styles 2-5 "and" means
# "combined with": a verb structure whose [NOUN] slot gets the noun.
DEFAULT_PROMPT_STYLE = 2  # the paper's main experiments' style (its Figure 6 picks it)
PROMPT_STYLES: dict[int, str] = {
    1: "Pick up the [NOUN].",
    2: "[RELEVANT VERB] and [SYNONYM NOUN].",
    3: "[RELEVANT VERB] and [RANDOM NOUN].",
    4: "[IRRELEVANT VERB] and [SYNONYM NOUN].",
    5: "[IRRELEVANT VERB] and [RANDOM NOUN].",
    6: "[Snippets from Shakespeare].",
}

_STYLE_ONE = "Pick up the [NOUN]"
_DEFAULT_NOUN = "object"  # what a user prompt's [NOUN] becomes when the scene lists no objects


def _parse_lines(text: str) -> tuple[str, ...]:
    """Entries of a one-entry-a-line text (any line endings): runs of whitespace (tabs,
    non-breaking spaces) made one space, ends stripped, blank and ``#`` lines skipped."""
    lines = (" ".join(line.split()) for line in text.splitlines())
    return tuple(line for line in lines if line and not line.startswith("#"))


def _unique(items: Sequence[str]) -> tuple[str, ...]:
    """``items`` without repeats (case-insensitive), first occurrence kept, order kept."""
    seen: set[str] = set()
    out = []
    for item in items:
        if item.lower() not in seen:
            seen.add(item.lower())
            out.append(item)
    return tuple(out)


_DATA = resources.files(__name__) / "data"


def _read_data(*parts: str) -> tuple[str, ...]:
    entries = _parse_lines(_DATA.joinpath(*parts).read_text(encoding="utf-8"))
    if not entries:
        raise RuntimeError(f"packaged prompt data file {'/'.join(parts)} has no entries")
    return entries


def _read_folder(folder: str) -> dict[str, tuple[str, ...]]:
    """``{stem: entries}`` for every ``.txt`` file in a data folder, sorted by name."""
    files = sorted(
        (f for f in _DATA.joinpath(folder).iterdir() if f.name.endswith(".txt")),
        key=lambda f: f.name,
    )
    return {f.name[: -len(".txt")]: _unique(_read_data(folder, f.name)) for f in files}


RELEVANT_VERBS: tuple[str, ...] = _read_data("relevant_verbs.txt")
IRRELEVANT_VERBS: tuple[str, ...] = _read_data("irrelevant_verbs.txt")
SHAKESPEARE: tuple[str, ...] = _read_data("shakespeare.txt")
# Object class (lower case) -> synonym nouns. Add a class with an entry here or a data file.
SYNONYMS: dict[str, tuple[str, ...]] = _read_folder("synonyms")
# Classes whose random nouns the paper lists explicitly (only "bag"); these win over the default.
_RANDOM_NOUN_OVERRIDES: dict[str, tuple[str, ...]] = _read_folder("random_nouns")


def _class_key(object_class: str) -> str:
    return str(object_class).strip().lower()


def _known_classes() -> str:
    return ", ".join(sorted(SYNONYMS))


def random_nouns(object_class: str) -> tuple[str, ...]:
    """Nouns that name something other than ``object_class``, for prompt styles 3 and 5.

    As in the paper, random nouns are taken from the synonym lists: all other classes' synonyms
    (in class order, without repeats or any of this class's own synonyms), unless the class has a
    list of its own in ``data/random_nouns/``: "bag" has the paper's list, kept as printed, whose
    last four entries are also bag synonyms.
    """
    key = _class_key(object_class)
    if key not in SYNONYMS:
        raise ValueError(
            f"no synonyms for object class {object_class!r}; known classes: {_known_classes()}"
        )
    if key in _RANDOM_NOUN_OVERRIDES:
        return _RANDOM_NOUN_OVERRIDES[key]
    own = {noun.lower() for noun in SYNONYMS[key]}
    others = (noun for cls, nouns in SYNONYMS.items() if cls != key for noun in nouns)
    return _unique([noun for noun in others if noun.lower() not in own])


def fill_template(template: str, noun: str) -> str:
    """A verb structure (or style 1's template) as a sentence about ``noun``.

    ``[NOUN]`` is replaced by ``noun`` as written, the first letter is upper-cased and a full stop
    is added unless the sentence already ends in ``.``, ``!`` or ``?``.
    """
    sentence = template.replace(NOUN_SLOT, noun).strip()
    if not sentence:
        return sentence
    sentence = sentence[0].upper() + sentence[1:]
    return sentence if sentence[-1] in ".!?" else sentence + "."


def _choose(items: Sequence[str], rng: np.random.Generator) -> str:
    return items[int(rng.integers(len(items)))]


def _object_list(objects: Sequence[str]) -> list[str]:
    if isinstance(objects, str):  # a bare class name would be read as a list of letters
        raise TypeError(f"objects must be a sequence of class names, not the string {objects!r}")
    return [str(name).strip() for name in objects]


def _check_style(style: int) -> None:
    check_choice("prompt style", style, PROMPT_STYLES)


def sample_instruction(style: int, objects: Sequence[str], rng: np.random.Generator) -> str:
    """One instruction of the paper's prompt ``style`` (1-6) about an object in the scene.

    ``objects`` are the class names in the scene (an env's ``info["objects"]``); one of them is
    picked uniformly, then a verb structure and a noun uniformly. Style 1 names the class itself,
    styles 2/4 use one of its synonyms, 3/5 one of its random nouns, 6 ignores ``objects``.
    """
    _check_style(style)
    if style == 6:
        return _choose(SHAKESPEARE, rng)
    names = _object_list(objects)
    if not names:
        raise ValueError(f"prompt style {style} needs at least one object class in the scene")
    unknown = sorted({name for name in names if _class_key(name) not in SYNONYMS})
    if unknown:
        raise ValueError(
            f"no synonyms for object class(es) {', '.join(map(repr, unknown))}; "
            f"known classes: {_known_classes()}"
        )
    target = _class_key(_choose(names, rng))
    if style == 1:
        return fill_template(_STYLE_ONE, target)
    verbs = RELEVANT_VERBS if style in (2, 3) else IRRELEVANT_VERBS
    verb = _choose(verbs, rng)
    nouns = SYNONYMS[target] if style in (2, 4) else random_nouns(target)
    return fill_template(verb, _choose(nouns, rng))


def load_prompt_file(path: str | os.PathLike) -> tuple[str, ...]:
    """Instructions from a UTF-8 text file, one a line (blank lines and ``#`` comments skipped),
    as editors save it: with or without a byte-order mark (UTF-16 too, where one says so), with
    Unix, Windows or old Mac line endings."""
    expected = "a UTF-8 text file with one instruction a line (lines starting with '#' skipped)"
    file = Path(path)
    if not file.is_file():
        what = "is a directory" if file.is_dir() else "not found"
        raise ValueError(f"prompt file {str(path)!r} {what}; expected {expected}")
    try:
        raw = file.read_bytes()
        utf16 = raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE))
        text = raw.decode("utf-16" if utf16 else "utf-8-sig")  # either drops its mark
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(
            f"cannot read prompt file {str(path)!r} ({exc}); expected {expected}"
        ) from exc
    prompts = _parse_lines(text)
    if not prompts:
        raise ValueError(f"prompt file {str(path)!r} has no instruction; expected {expected}")
    return prompts


def _as_prompts(prompts: Sequence[str] | str | os.PathLike) -> tuple[str, ...]:
    if isinstance(prompts, (str, os.PathLike)):
        try:
            return load_prompt_file(prompts)
        except ValueError as exc:
            if isinstance(prompts, str) and not Path(prompts).exists():
                hint = "; to give one instruction, pass a list: prompts=[...]"
                raise ValueError(f"{exc}{hint}") from None
            raise
    items = list(prompts)
    if not items:
        raise ValueError("prompts is empty; give at least one instruction or a prompt file path")
    bad = [item for item in items if not isinstance(item, str)]
    if bad:
        raise TypeError(f"prompts must be strings; got {bad[0]!r}")
    stripped = tuple(item.strip() for item in items)
    if not all(stripped):
        raise ValueError("prompts contains an empty instruction")
    return stripped


class PromptSampler:
    """What the reward wrappers use: a style, or user prompts (a list, or a file path).

    ``PromptSampler(style=2)`` samples the paper's prompt style (1-6, default 2, the paper's
    choice for its main experiments). ``PromptSampler(prompts=...)`` samples the given
    instructions uniformly instead; ``style`` is then ignored. ``prompts`` is a list of
    instructions or the path of a file for :func:`load_prompt_file` (a plain ``str`` is a path).
    A ``[NOUN]`` in a user prompt becomes a synonym of an object in the scene (the class name
    itself when the class has no synonyms, "object" when the scene lists none); the rest of the
    prompt is used as written. Everything is checked here, so a bad config fails at construction.
    """

    def __init__(
        self,
        style: int | None = 2,
        prompts: Sequence[str] | str | os.PathLike | None = None,
    ) -> None:
        self._prompts: tuple[str, ...] | None = None
        self._style: int | None = None
        if prompts is not None:
            self._prompts = _as_prompts(prompts)
        elif style is None:
            raise ValueError("give a prompt style (1-6) or prompts (a list or a file path)")
        else:
            _check_style(style)
            self._style = style

    @property
    def style(self) -> int | None:
        """The paper's prompt style sampled, or None when user prompts are used."""
        return self._style

    @property
    def prompts(self) -> tuple[str, ...] | None:
        """The user prompts sampled, or None when a style is used."""
        return self._prompts

    def sample(self, objects: Sequence[str], rng: np.random.Generator) -> str:
        """One instruction for a scene holding ``objects`` (class names), drawn with ``rng``."""
        if self._prompts is None:
            assert self._style is not None
            return sample_instruction(self._style, objects, rng)
        prompt = _choose(self._prompts, rng)
        if NOUN_SLOT not in prompt:
            return prompt
        names = _object_list(objects)
        if not names:
            return prompt.replace(NOUN_SLOT, _DEFAULT_NOUN)
        target = _choose(names, rng)
        synonyms = SYNONYMS.get(_class_key(target))
        noun = _choose(synonyms, rng) if synonyms else target
        return prompt.replace(NOUN_SLOT, noun)

    def __repr__(self) -> str:
        if self._prompts is None:
            return f"PromptSampler(style={self._style})"
        return f"PromptSampler(prompts=<{len(self._prompts)} instructions>)"


__all__ = [
    "DEFAULT_PROMPT_STYLE",
    "IRRELEVANT_VERBS",
    "NOUN_SLOT",
    "PROMPT_STYLES",
    "RELEVANT_VERBS",
    "SHAKESPEARE",
    "SYNONYMS",
    "PromptSampler",
    "fill_template",
    "load_prompt_file",
    "random_nouns",
    "sample_instruction",
]
