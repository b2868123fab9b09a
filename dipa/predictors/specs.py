"""The command line's predictor specs without torch: labels (LABEL=SPEC and the derived
short ones) and the installed plugins' names, for checks made before anything loads."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

from dipa.errors import UserInputError

ENTRY_POINT_GROUP = "dipa_sumo.predictors"


def refuse_repeated(specs: list[str]) -> None:
    """One UserInputError for a predictor spec named more than once."""
    for i, text in enumerate(specs):
        if text in specs[:i]:
            raise UserInputError(f"predictor {text!r} is given twice; name each predictor once")


def predictor_labels(specs: list[str]) -> list[str]:
    """Short names for outputs: `dipa` and `cv` for the shipped ones, scheme:file-stem for
    files (scheme:folder/stem where two stems clash), an outside predictor's spec as given.
    A spec given twice is refused: its predictions would be written twice under one name."""
    refuse_repeated(specs)

    def label(text: str, parents: int) -> str:
        scheme, _, rest = text.partition(":")
        if not rest or scheme == "py":
            return text
        path = Path(rest)
        return f"{scheme}:" + "/".join([*path.parent.parts[len(path.parent.parts) - parents:], path.stem])

    for parents in range(8):
        labels = [label(t, parents) for t in specs]
        if len(set(labels)) == len(labels):
            return labels
    return specs


def labelled_specs(texts: list[str]) -> dict[str, str]:
    """--predictor values (SPEC or LABEL=SPEC) -> {label: spec}, in the order given: the
    labels given, and predictor_labels' for the rest. One UserInputError for a label that
    names two predictors, so that no output merges two of them."""
    split = [split_label(t) for t in texts]
    refuse_repeated([spec for _, spec in split])
    derived = iter(predictor_labels([spec for label, spec in split if label is None]))
    labels = [label if label is not None else next(derived) for label, _ in split]
    for i, label in enumerate(labels):
        if label in labels[:i]:
            raise UserInputError(f"two predictors are labelled {label!r}; give one of them its own label as "
                                 "--predictor LABEL=SPEC")
    return dict(zip(labels, (spec for _, spec in split)))


def split_label(text: str) -> tuple[str | None, str]:
    """`LABEL=SPEC` -> (LABEL, SPEC); a spec without a label -> (None, text). A label is
    letters, digits and `_ . + -`; anything else before an `=` (a `:` or `/` of a spec or
    path) makes the whole text a spec."""
    label, eq, spec = text.partition("=")
    if eq and label and all(c.isalnum() or c in "_.+-" for c in label):
        if not spec:
            raise UserInputError(f"--predictor {text!r}: the label {label!r} names no spec; use LABEL=SPEC")
        return label, spec
    return None, text


def known_plugins_line() -> str:
    """The installed plugins' names, for the error of an unknown spec ('' when there are none)."""
    names = sorted(installed_plugins())
    return f"installed plugins: {', '.join(names)}" if names else ""


def installed_plugins() -> dict[str, importlib.metadata.EntryPoint]:
    """The predictors installed packages register, by name."""
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}
