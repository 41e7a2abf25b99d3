"""The drives' object dictionaries: parsed once per file and node id, also across processes."""

from __future__ import annotations

import shutil

import canopen
import pytest

from drivers import object_dictionary
from drivers.epos_settings import DEFAULT_DCF
from drivers.object_dictionary import cache_folder, load_dictionary


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("OMNIFORMATION_CACHE", str(tmp_path / "cache"))
    object_dictionary._parsed.cache_clear()  # a new process: only the disk remembers
    yield tmp_path / "cache" / "dictionaries"
    object_dictionary._parsed.cache_clear()


def refuse_to_parse(monkeypatch) -> None:
    def parse(*_args, **_kwargs):
        raise AssertionError("parsed again")

    monkeypatch.setattr(canopen, "import_od", parse)


def summary(od: canopen.ObjectDictionary) -> list:
    return [
        (v.index, v.subindex, v.default, v.value)
        for v in od.values()
        if isinstance(v, canopen.objectdictionary.ODVariable)
    ]


def test_a_restarted_process_reads_the_parsed_dictionary_from_the_cache(cache, monkeypatch):
    first = load_dictionary(DEFAULT_DCF, 2)
    assert cache_folder() == cache and len(list(cache.glob("*.pickle"))) == 1
    object_dictionary._parsed.cache_clear()
    refuse_to_parse(monkeypatch)
    again = load_dictionary(DEFAULT_DCF, 2)
    assert again is not first and summary(again) == summary(first)
    assert again[0x1800][1].default & 0x7FF == 0x180 + 2  # the TxPDO's COB-ID: $NODEID resolved for node 2


def test_each_node_id_and_each_file_content_has_its_own_entry(cache, tmp_path, monkeypatch):
    one, three = load_dictionary(DEFAULT_DCF, 1), load_dictionary(DEFAULT_DCF, 3)
    assert (one[0x1800][1].default & 0x7FF, three[0x1800][1].default & 0x7FF) == (0x181, 0x183)
    edited = tmp_path / "edited.dcf"
    shutil.copy(DEFAULT_DCF, edited)
    edited.write_text(
        edited.read_text(encoding="utf-8").replace("VendorName=", "VendorName=edited ", 1), encoding="utf-8"
    )
    load_dictionary(edited, 1)
    assert len(list(cache.glob("*.pickle"))) == 3


def test_a_broken_or_unwritable_cache_only_means_parsing(cache, monkeypatch):
    load_dictionary(DEFAULT_DCF, 1)
    (entry,) = cache.glob("*.pickle")
    entry.write_bytes(entry.read_bytes()[:1000])  # a truncated entry (a power cut while writing)
    object_dictionary._parsed.cache_clear()
    assert load_dictionary(DEFAULT_DCF, 1)[0x1800][1].default & 0x7FF == 0x181
    assert len(entry.read_bytes()) > 1000  # parsed and written again
    object_dictionary._parsed.cache_clear()
    shutil.rmtree(cache)
    cache.write_text("not a folder")  # unwritable for root too (modes would not stop root)
    assert load_dictionary(DEFAULT_DCF, 1)[0x1800][1].default & 0x7FF == 0x181
