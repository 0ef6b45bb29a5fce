"""Prompt data transcribed from the LAMP paper, and the samplers built on it."""

from __future__ import annotations

import re
from itertools import product
from pathlib import Path

import numpy as np
import pytest

from lamp_rewards import prompts as P

PAPER = Path("/work/shared/paper/000_ac55d3f1b8e9d2e2.txt")
DATA = Path(P.__file__).parent / "data"
CLASSES = (
    "bag", "bowl", "cap", "earphone", "faucet", "jar",
    "knife", "laptop", "mug", "pot", "telephone",
)  # fmt: skip
# The paper's "Nouns" table for "bag", row by row, as printed ("vase" twice, "lunch  bag").
PAPER_BAG_ROWS = [
    ("bag", "cap"), ("handbag", "hat"), ("purse", "snapback"), ("clutch", "faucet"),
    ("tote", "tap"), ("backpack", "vase"), ("knapsack", "flask"), ("satchel", "earphone"),
    ("shoulder bag", "earpiece"), ("duffel bag", "knife"), ("messenger bag", "blade"),
    ("grip", "laptop"), ("briefcase", "notebook"), ("pouch", "vase"), ("fanny pack", "flowerpot"),
    ("drawstring", "telephone"), ("beach bag", "flip phone"), ("grocery shop", "handle"),
    ("shopping bag", "lever"), ("gift bag", "gift bag"), ("lunch bag", "lunch  bag"),
    ("laptop bag", "laptop bag"), ("travel bag", "travel bag"),
]  # fmt: skip
SCENE = ["mug", "knife", "bowl"]


@pytest.fixture(scope="module")
def paper() -> str:
    """The paper's LaTeX with table markup and escapes removed and whitespace collapsed."""
    if not PAPER.is_file():
        pytest.skip(f"paper source not found at {PAPER}")
    text = PAPER.read_text(encoding="utf-8")
    text = text.replace(r"\rowcolor[gray]{0.95}", " ").replace(r"\textquotesingle", "'")
    text = text.replace(r"\&", "&").replace("{}", "").replace("\\\\", " \\\\ ")
    return re.sub(r"\s+", " ", text)


def squash(text: str) -> str:
    return re.sub(r"\s+", " ", text).strip()


def raw_entries(path: Path) -> list[str]:
    """A data file's entries as written, repeats included (the loader drops repeats)."""
    lines = (line.strip() for line in path.read_text(encoding="utf-8").splitlines())
    return [line for line in lines if line and not line.startswith("#")]


def sentences(verbs, nouns) -> set[str]:
    return {P.fill_template(verb, noun) for verb, noun in product(verbs, nouns)}


def synonyms_of(objects) -> list[str]:
    return [noun for obj in objects for noun in P.SYNONYMS[obj]]


def random_of(objects) -> list[str]:
    return [noun for obj in objects for noun in P.random_nouns(obj)]


# --- counts and data ------------------------------------------------------------------------------


def test_counts():
    assert len(P.RELEVANT_VERBS) == len(set(P.RELEVANT_VERBS)) == 40
    assert len(P.IRRELEVANT_VERBS) == len(set(P.IRRELEVANT_VERBS)) == 40
    assert len(P.SHAKESPEARE) == len(set(P.SHAKESPEARE)) == 40
    assert all(verb.count(P.NOUN_SLOT) == 1 for verb in P.RELEVANT_VERBS + P.IRRELEVANT_VERBS)
    assert sorted(P.PROMPT_STYLES) == [1, 2, 3, 4, 5, 6]


def test_synonym_classes_match_the_pretraining_env():
    from lamp_envs.objects import OBJECT_CLASSES

    assert tuple(P.SYNONYMS) == CLASSES
    assert set(P.SYNONYMS) == set(OBJECT_CLASSES)


@pytest.mark.parametrize("cls", CLASSES)
def test_synonym_files_have_no_duplicates(cls):
    entries = raw_entries(DATA / "synonyms" / f"{cls}.txt")
    assert len(entries) >= 30
    assert len({e.lower() for e in entries}) == len(entries)
    assert P.SYNONYMS[cls] == tuple(entries)
    assert P.SYNONYMS[cls][0] == cls  # the class name itself comes first


def test_no_noun_is_a_synonym_of_two_classes():
    owners: dict[str, list[str]] = {}
    for cls, nouns in P.SYNONYMS.items():
        for noun in nouns:
            owners.setdefault(noun.lower(), []).append(cls)
    assert {noun: c for noun, c in owners.items() if len(c) > 1} == {}


def test_bag_nouns_are_the_papers():
    paper_synonyms = [syn for syn, _ in PAPER_BAG_ROWS]
    assert P.SYNONYMS["bag"][: len(paper_synonyms)] == tuple(paper_synonyms)
    paper_random = list(dict.fromkeys(squash(noun) for _, noun in PAPER_BAG_ROWS))
    assert P.random_nouns("bag") == tuple(paper_random)
    assert len(paper_random) == 22  # 23 rows, "vase" printed twice


def test_random_nouns_come_from_other_classes():
    for cls in CLASSES:
        nouns = P.random_nouns(cls)
        assert len(nouns) == len(set(nouns))
        others = set(synonyms_of(c for c in CLASSES if c != cls))
        if cls == "bag":  # the paper's list, which repeats four of bag's own synonyms
            assert set(nouns) - others == {"gift bag", "lunch bag", "laptop bag", "travel bag"}
        else:
            assert set(nouns) == others


def test_verbatim_examples():
    assert P.RELEVANT_VERBS[0] == "Pick up the [NOUN]"
    assert P.RELEVANT_VERBS[-1] == "The [NOUN] is taken up by the robotic gripper"
    assert P.IRRELEVANT_VERBS[0] == "The [NOUN] is seized"
    assert P.IRRELEVANT_VERBS[24] == "Position the end effector to fold the [NOUN]"
    assert P.IRRELEVANT_VERBS[-1] == "Wipe the [NOUN]"
    assert P.SHAKESPEARE[0] == "Holla, Barnardo."
    assert P.SHAKESPEARE[3] == "Welcome, Horatio.\u2014Welcome, good Marcellus."
    assert P.SHAKESPEARE[8] == "Horatio says \u2019tis but our fantasy"
    assert P.SHAKESPEARE[31] == "Was gag\u00e8d by our king, which had returned"
    assert P.SHAKESPEARE[-1] == "BARNARDO"
    assert P.PROMPT_STYLES[1] == "Pick up the [NOUN]."
    assert P.PROMPT_STYLES[5] == "[IRRELEVANT VERB] and [RANDOM NOUN]."


def test_data_matches_the_paper_source(paper):
    for relevant, irrelevant in zip(P.RELEVANT_VERBS, P.IRRELEVANT_VERBS, strict=True):
        assert f" {relevant} & {irrelevant} \\\\" in paper  # same row of the verb table
    for snippet in P.SHAKESPEARE:
        assert f" {snippet} \\\\" in paper
    for synonym, random in PAPER_BAG_ROWS:
        assert f" {synonym} & {squash(random)} \\\\" in paper
    for template in P.PROMPT_STYLES.values():
        assert f"\\texttt{{{template}}}" in paper


# --- sentences ------------------------------------------------------------------------------------


def test_fill_template():
    assert P.fill_template("Lift the [NOUN] with your hands", "satchel") == (
        "Lift the satchel with your hands."
    )
    assert P.fill_template("The [NOUN] is shaken", "DJ headphones") == (
        "The DJ headphones is shaken."
    )
    assert P.fill_template("[NOUN] on the table", "mug") == "Mug on the table."
    assert P.fill_template("Is the [NOUN] clean?", "mug") == "Is the mug clean?"


@pytest.mark.parametrize(
    ("style", "verbs", "nouns"),
    [
        (2, P.RELEVANT_VERBS, synonyms_of),
        (3, P.RELEVANT_VERBS, random_of),
        (4, P.IRRELEVANT_VERBS, synonyms_of),
        (5, P.IRRELEVANT_VERBS, random_of),
    ],
)
def test_styles_2_to_5_use_the_right_verbs_and_nouns(style, verbs, nouns):
    rng = np.random.default_rng(1)
    allowed = sentences(verbs, nouns(SCENE))
    for _ in range(100):
        assert P.sample_instruction(style, SCENE, rng) in allowed
    for obj in SCENE:  # with one object the noun is of that object, not another kind
        wrong = random_of([obj]) if nouns is synonyms_of else synonyms_of([obj])
        drawn = {P.sample_instruction(style, [obj], rng) for _ in range(30)}
        assert drawn <= sentences(verbs, nouns([obj]))
        assert not drawn & sentences(verbs, wrong)


def test_style_1_names_the_class_and_picks_objects_uniformly():
    rng = np.random.default_rng(2)
    drawn = [P.sample_instruction(1, SCENE, rng) for _ in range(300)]
    counts = {obj: drawn.count(f"Pick up the {obj}.") for obj in SCENE}
    assert sum(counts.values()) == 300
    assert all(60 < n < 140 for n in counts.values()), counts


def test_style_6_ignores_objects():
    rng = np.random.default_rng(3)
    assert P.sample_instruction(6, [], rng) in P.SHAKESPEARE
    assert P.sample_instruction(6, ["not-a-class"], rng) in P.SHAKESPEARE


@pytest.mark.parametrize("style", sorted(P.PROMPT_STYLES))
def test_seeded_sampling_is_deterministic(style):
    def draw(seed: int) -> list[str]:
        rng = np.random.default_rng(seed)
        return [P.sample_instruction(style, SCENE, rng) for _ in range(20)]

    assert draw(7) == draw(7)
    sampler = P.PromptSampler(style=style)
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    assert [sampler.sample(SCENE, a) for _ in range(20)] == draw(7)
    assert [sampler.sample(SCENE, b) for _ in range(20)] == draw(7)
    assert draw(7) != draw(8)


# --- errors ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("style", [0, 7, -1, True, None, "2"])
def test_unknown_style(style):
    with pytest.raises(ValueError, match="unknown prompt style .*; valid: 1, 2, 3, 4, 5, 6"):
        P.sample_instruction(style, SCENE, np.random.default_rng(0))


@pytest.mark.parametrize("style", [1, 2, 3, 4, 5])
def test_object_errors(style):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="known classes: bag, bowl, cap"):
        P.sample_instruction(style, ["mug", "widget"], rng)
    with pytest.raises(ValueError, match="at least one object"):
        P.sample_instruction(style, [], rng)
    with pytest.raises(TypeError, match="sequence of class names"):
        P.sample_instruction(style, "mug", rng)
    with pytest.raises(ValueError, match="known classes"):
        P.random_nouns("widget")


def test_load_prompt_file(tmp_path):
    path = tmp_path / "prompts.txt"
    path.write_text("# my prompts\n\n  Open the drawer  \nPush the [NOUN] sideways\n# done\n")
    assert P.load_prompt_file(path) == ("Open the drawer", "Push the [NOUN] sideways")
    assert P.load_prompt_file(str(path)) == P.load_prompt_file(path)


EDITOR_SAVES = {
    # Windows Notepad's UTF-8: a byte-order mark, CRLF, trailing blank lines
    "utf-8 with BOM, CRLF": "\ufeff# my prompts\r\nOpen the drawer\r\n\r\n".encode() + b"\r\n",
    "utf-16 (Notepad's 'Unicode')": "# my prompts\r\nOpen the drawer\r\n".encode("utf-16"),
    "classic Mac CR": b"# my prompts\rOpen the drawer\r\r",
    "tabs and no-break spaces": "Open\tthe\u00a0 drawer \n\n\n".encode(),
}


@pytest.mark.parametrize("editor", sorted(EDITOR_SAVES))
def test_a_prompt_file_as_editors_save_it(tmp_path, editor):
    # the BOM used to stay in the first prompt (and kept a first '#' line from being a comment)
    path = tmp_path / "prompts.txt"
    path.write_bytes(EDITOR_SAVES[editor])
    assert P.load_prompt_file(path) == ("Open the drawer",)


@pytest.mark.parametrize("case", ["missing", "directory", "not utf-8", "comments only"])
def test_load_prompt_file_errors(tmp_path, case):
    path = tmp_path / "prompts.txt"
    if case == "directory":
        path.mkdir()
    elif case == "not utf-8":
        path.write_bytes(b"Pick up the caf\xe9 mug\n")
    elif case == "comments only":
        path.write_text("# nothing here\n\n   \n")
    with pytest.raises(ValueError, match="one instruction a line"):
        P.load_prompt_file(path)


# --- PromptSampler --------------------------------------------------------------------------------


def test_sampler_user_prompts(tmp_path):
    rng = np.random.default_rng(4)
    sampler = P.PromptSampler(prompts=["Push the [NOUN] sideways", "Open the drawer"])
    assert sampler.style is None and len(sampler.prompts) == 2
    drawn = {sampler.sample(["bag"], rng) for _ in range(200)}
    assert "Open the drawer" in drawn
    pushes = drawn - {"Open the drawer"}
    assert len(pushes) > 10
    assert pushes <= {f"Push the {noun} sideways" for noun in P.SYNONYMS["bag"]}
    assert sampler.sample(["widget"], np.random.default_rng(0)) in {
        "Push the widget sideways",
        "Open the drawer",
    }
    assert {sampler.sample([], rng) for _ in range(50)} == {
        "Push the object sideways",
        "Open the drawer",
    }
    path = tmp_path / "prompts.txt"
    path.write_text("# one\nWipe the [NOUN]\n")
    from_file = P.PromptSampler(style=99, prompts=path)  # prompts given: style ignored
    assert from_file.style is None and from_file.prompts == ("Wipe the [NOUN]",)
    assert from_file.sample(["mug"], rng).removeprefix("Wipe the ") in P.SYNONYMS["mug"]


def test_sampler_validates_at_construction(tmp_path):
    with pytest.raises(ValueError, match="style"):
        P.PromptSampler(style=None)
    with pytest.raises(ValueError, match="unknown prompt style 9; valid: 1, 2"):
        P.PromptSampler(style=9)
    with pytest.raises(ValueError, match="empty"):
        P.PromptSampler(prompts=[])
    with pytest.raises(ValueError, match="empty instruction"):
        P.PromptSampler(prompts=["Open the drawer", "  "])
    with pytest.raises(TypeError, match="strings"):
        P.PromptSampler(prompts=["Open the drawer", 3])
    with pytest.raises(ValueError, match="pass a list"):
        P.PromptSampler(prompts="Pick up the mug.")  # a str is a path, not an instruction
    with pytest.raises(ValueError, match="one instruction a line"):
        P.PromptSampler(prompts=tmp_path)
    assert P.PromptSampler().style == 2
