"""docs/PROTOCOL.md is what the message types, the codec and the ACL say today, and says it for every field."""
from __future__ import annotations

import dataclasses

import pytest

from procs import ROOT
from protocol import codec
from protocol.messages import Pose
from standoff.protocol_doc import render


def test_protocol_md_is_up_to_date() -> None:
    on_disk = (ROOT / "docs" / "PROTOCOL.md").read_text()
    assert on_disk == render(), "docs/PROTOCOL.md is stale: run `standoff protocol-doc` (or `make protocol-doc`)"


def test_every_field_of_every_message_has_a_row_with_its_meaning() -> None:
    text = render()
    for kind, cls in codec.KINDS.items():
        section = text.split(f"### `{kind}`: {cls.__name__}\n", 1)[1].split("\n### ", 1)[0]
        for f in dataclasses.fields(cls):
            row = next(line for line in section.splitlines() if line.startswith(f"| `{f.name}` |"))
            meaning = row.split(" | ")[3]
            assert meaning.strip(), f"{kind}.{f.name} has no unit or meaning in protocol/messages.py"
    for r in codec.REASONS:
        assert f"| `{r}` |" in text


@dataclasses.dataclass(frozen=True)
class _PoseWithMore(Pose):
    battery: float = 0.0  # [V] a field added to the message without regenerating the file


def test_a_field_added_to_a_message_makes_the_file_stale(monkeypatch: pytest.MonkeyPatch) -> None:
    before = render()
    monkeypatch.setitem(codec.KINDS, "pose", _PoseWithMore)
    after = render()
    assert after != before and "| `battery` | float | no (default `0.0`) | [V] a field added" in after
