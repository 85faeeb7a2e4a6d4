"""field_world.signing: canonical form, HMAC-SHA256 tags and the per-run key file."""

import hashlib
import hmac
import os
import stat

import numpy as np
import pytest

from field_world.signing import (KEY_BYTES, SigningError, canonical_bytes, create_key_file, load_key_file, sign,
                               verify)

KEY = bytes(range(32))
FIELDS = {"experiment_id": "exp-1", "sortie_index": 2, "speed": 5.5, "hover_rate_per_row": np.array([0.5, 1.25]),
          "final": True}


def test_canonical_form_by_hand():
    expected = "\n".join([
        "kind=upload",
        "experiment_id=s:" + "exp-1".encode().hex(),
        "final=b:1",
        "hover_rate_per_row=F:" + np.array([0.5, 1.25], dtype="<f8").tobytes().hex(),
        "sortie_index=i:2",
        "speed=f:" + (5.5).hex(),
    ]).encode()
    assert canonical_bytes("upload", FIELDS) == expected
    assert sign(KEY, "upload", FIELDS) == hmac.new(KEY, expected, hashlib.sha256).hexdigest()


def test_field_order_and_container_types_do_not_matter():
    other = dict(reversed(list(FIELDS.items())))
    other["hover_rate_per_row"] = [0.5, 1.25]                    # a list, or an array.array on the wire
    assert sign(KEY, "upload", other) == sign(KEY, "upload", FIELDS)


@pytest.mark.parametrize("name,value", [("experiment_id", "exp-2"), ("sortie_index", 3), ("speed", 5.5000001),
                                        ("hover_rate_per_row", np.array([0.5, 1.2500001])), ("final", False)])
def test_any_change_breaks_the_tag(name, value):
    tag = sign(KEY, "upload", FIELDS)
    changed = dict(FIELDS, **{name: value})
    assert not verify(KEY, "upload", changed, tag)
    assert verify(KEY, "upload", FIELDS, tag)


def test_kind_key_and_malformed_tags():
    tag = sign(KEY, "upload", FIELDS)
    assert not verify(KEY, "broadcast", FIELDS, tag)               # an upload's tag is no broadcast's
    assert not verify(bytes(32), "upload", FIELDS, tag)
    for bad in ("", tag[:-1], tag.upper() + "0", None, 7):
        assert not verify(KEY, "upload", FIELDS, bad)
    assert sign(KEY, "x", {"z": -0.0}) != sign(KEY, "x", {"z": 0.0})   # exact: the sign bit counts


def test_key_file_is_private_and_round_trips(tmp_path):
    path = str(tmp_path / "run.key")
    key = create_key_file(path)
    assert len(key) == KEY_BYTES and load_key_file(path) == key
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    with pytest.raises(FileExistsError):
        create_key_file(path)                                      # never overwritten
    assert load_key_file(path) == key


def test_bad_key_files_are_named(tmp_path):
    missing = str(tmp_path / "none.key")
    with pytest.raises(SigningError, match="none.key: cannot read"):
        load_key_file(missing)
    loose = tmp_path / "loose.key"
    loose.write_text("00" * 32)
    os.chmod(loose, 0o644)
    with pytest.raises(SigningError, match="readable by others"):
        load_key_file(str(loose))
    for name, text in (("short.key", "00" * 31), ("junk.key", "not a key")):
        p = tmp_path / name
        p.write_text(text)
        os.chmod(p, 0o600)
        with pytest.raises(SigningError, match=f"{name}: not a key file"):
            load_key_file(str(p))
    with pytest.raises(SigningError, match="cannot sign"):
        canonical_bytes("x", {"a": object()})
