"""The request-body depth scan (issue 18): one pass over the bytes, equal to the nesting of the parsed JSON."""

from __future__ import annotations

import json
import random
from typing import Any

from app.api.middleware import json_depth

TRICKY = ['"', "\\", '\\"', "[", "]", "{", "}", '"]', '\\\\"', "\\\\", "é", "\n", "x"]


def depth(value: Any) -> int:
    """The nesting of arrays and objects, computed on the parsed value (the independent answer)."""
    if isinstance(value, list):
        return 1 + max((depth(v) for v in value), default=0)
    if isinstance(value, dict):
        return 1 + max((depth(v) for v in value.values()), default=0)
    return 0


def random_value(rng: random.Random, level: int) -> Any:
    kind = rng.randrange(5 if level < 12 else 3)
    if kind == 0:
        return "".join(rng.choice(TRICKY) for _ in range(rng.randrange(6)))
    if kind == 1:
        return rng.choice([0, -1.5e300, True, None])
    if kind == 2:
        return rng.randrange(10**6)
    if kind == 3:
        return [random_value(rng, level + 1) for _ in range(rng.randrange(4))]
    return {"".join(rng.choice(TRICKY) for _ in range(3)): random_value(rng, level + 1) for _ in range(rng.randrange(4))}


def test_depth_matches_the_parsed_nesting_with_quotes_backslashes_and_brackets_in_strings() -> None:
    rng = random.Random(18)
    for _ in range(800):
        value = random_value(rng, 0)
        text = json.dumps(value, ensure_ascii=rng.random() < 0.5)
        assert json_depth(text.encode()) == depth(json.loads(text)), text


def test_a_string_of_escaped_quotes_that_never_closes_hides_no_brackets() -> None:
    hostile = b'{"name": "' + b'\\"' * 500_000 + b"[[[["
    assert json_depth(hostile) == 1  # the brackets are inside the open string
    assert json_depth(b"[" * 100 + b"]" * 100) == 100
    assert json_depth(b'["\\\\"' + b"[" * 70) == 71  # an escaped backslash closes nothing: the quote after it does
    assert json_depth(b"") == 0
