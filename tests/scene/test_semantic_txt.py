"""Tests of the annotation file reader and writer (simview/scene/semantic_txt.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simview.errors import SimViewError
from simview.scene import semantic_txt


def write_txt(path: Path, body: str) -> Path:
    path.write_text("HM3D Semantic Annotations\n" + body)
    return path


# --------------------------------------------------------------------------- txt parser


def test_parse_quotes_commas_case_blank_lines(tmp_path: Path) -> None:
    p = write_txt(
        tmp_path / "a.semantic.txt",
        '1,ff00aa,"chair",0\n'
        "\n"
        '2,00FF00,"table, dining",3\n'
        '3,AbCdEf,"shelf ""big"", wooden",-1\n'
        "   \n"
        '4, 123456 , "lamp", 2\n',
    )
    got = semantic_txt.parse_semantic_txt(p)
    assert got == [
        semantic_txt.SemanticEntry(1, "FF00AA", "chair", 0),
        semantic_txt.SemanticEntry(2, "00FF00", "table, dining", 3),
        semantic_txt.SemanticEntry(3, "ABCDEF", 'shelf "big", wooden', -1),
        semantic_txt.SemanticEntry(4, "123456", "lamp", 2),
    ]


@pytest.mark.parametrize(
    "bad",
    [
        "5,00FF00,table, dining,3",  # unquoted comma → 5 fields
        '5,00FF0,"x",1',  # 5 hex digits
        '5,GG0000,"x",1',  # not hex
        'five,00FF00,"x",1',  # id not an integer
        '0,00FF00,"x",1',  # id 0 is reserved
        '5,00FF00,"x",room',  # region not an integer
        '5,00FF00,"x"',  # 3 fields
        '5,00FF00,"x,1',  # unterminated quote
    ],
)
@pytest.mark.parametrize("blank_lines", [0, 2])
def test_bad_line_names_file_and_line(tmp_path: Path, bad: str, blank_lines: int) -> None:
    p = write_txt(tmp_path / "b.semantic.txt", '1,FF0000,"a",0\n' + "\n" * blank_lines + bad + "\n")
    lineno = 3 + blank_lines
    with pytest.raises(SimViewError, match=rf"b\.semantic\.txt:{lineno}:"):
        semantic_txt.parse_semantic_txt(p)


def test_header_duplicate_and_missing(tmp_path: Path) -> None:
    p = tmp_path / "c.semantic.txt"
    p.write_text('1,FF0000,"a",0\n')
    with pytest.raises(SimViewError, match=r"c\.semantic\.txt:1: first line must be"):
        semantic_txt.parse_semantic_txt(p)
    write_txt(p, '1,FF0000,"a",0\n1,00FF00,"b",0\n')
    with pytest.raises(SimViewError, match=r":3: instance id 1 already listed on line 2"):
        semantic_txt.parse_semantic_txt(p)
    with pytest.raises(SimViewError, match="not found"):
        semantic_txt.parse_semantic_txt(tmp_path / "nope.semantic.txt")


_category = st.text(
    alphabet=st.characters(blacklist_categories=("Cs", "Cc", "Zl", "Zp")), min_size=0, max_size=20
)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 0xFFFFFF), _category, st.integers(-1, 50)), min_size=1, max_size=8
    )
)
def test_format_parse_round_trip(tmp_path_factory: pytest.TempPathFactory, rows: list) -> None:
    entries = [
        semantic_txt.SemanticEntry(i + 1, f"{c:06X}", cat, r) for i, (c, cat, r) in enumerate(rows)
    ]
    p = tmp_path_factory.mktemp("rt") / "x.semantic.txt"
    p.write_text(semantic_txt.format_semantic_txt(entries))
    assert semantic_txt.parse_semantic_txt(p) == entries


# --------------------------------------------------------------------------- colour decoding


_line = st.one_of(
    st.text(max_size=40),
    st.builds(
        lambda i, c, cat, r: f"{i},{c},{cat},{r}",
        st.one_of(st.integers(-5, 10**12), st.text(max_size=4)),
        st.one_of(st.text("0123456789abcdefABCDEFxyz", max_size=8)),
        st.one_of(st.text(max_size=8), st.just('"chair"'), st.just('"a,b"'), st.just('"')),
        st.one_of(st.integers(-3, 99), st.text(max_size=3)),
    ),
)


@settings(max_examples=200, deadline=None)
@given(st.lists(_line, max_size=6), st.booleans(), st.binary(max_size=8))
def test_any_text_parses_or_is_refused(tmp_path_factory, lines, header, junk):
    p = tmp_path_factory.mktemp("txt") / "x.semantic.txt"
    body = "\n".join((["HM3D Semantic Annotations"] if header else []) + lines)
    p.write_bytes(body.encode("utf-8", "surrogatepass") + junk)
    try:
        entries = semantic_txt.parse_semantic_txt(p)
    except SimViewError as e:
        assert "\n" not in str(e)
        return
    for e in entries:
        assert e.id >= 1 and len(e.color) == 6
