"""Data sources, event file formats and prediction formats are registries (issue 31):
no `if source == ...` chains, no plain dicts; a plugin's entry works as a built-in's."""

import numpy as np
import pytest

from gmnn.data.io import FORMATS, KNOWN_FORMATS, EventFormat, read_events
from gmnn.data.sources import SOURCES, DataSource, source_of
from gmnn.inference.output import WRITERS, CsvPredictionWriter, formats, resolve_format, suffixes


def test_unknown_source_is_named_with_the_registered_ones():
    assert SOURCES.names() == ["esd", "synthetic"]
    with pytest.raises(ValueError, match=r"^data\.source: unknown data source 'kitti'; registered data source names: esd, synthetic"):
        source_of("kitti")
    from gmnn.training.config import compose
    from gmnn.training.train import validate_config

    with pytest.raises(ValueError, match=r"data\.source: unknown data source 'kitti'"):
        validate_config(compose("train", ["data.source=kitti", "output_dir=x"]))


def test_a_registered_source_names_its_classes_and_sensor():
    from gmnn.inference.segmenter import training_sensor_size
    from gmnn.viz.colors import class_names

    SOURCES.register("mine", DataSource("mine", reads_root=True, object_names=lambda: {1: "cup"}, sensor_size=(640, 480)))
    try:
        assert class_names(3, {"source": "mine"})[1] == "cup"
        assert training_sensor_size({"source": "mine"}) == (640, 480)
    finally:
        SOURCES.unregister("mine")
    assert class_names(16, {"source": "esd"})[11] == "unknown object 1"


def test_event_file_formats_are_a_registry(tmp_path):
    assert list(KNOWN_FORMATS)[:3] == [".mat", ".h5", ".hdf5"]  # the built-in ones in their order
    from gmnn.data.events import EventStream, make_events

    stream = EventStream(make_events(np.array([1, 2]), np.array([3, 4]), np.array([0, 5]), np.array([0, 1])))
    FORMATS.register(".xyz", EventFormat("a test format", read=lambda path, **kw: stream))
    try:
        (tmp_path / "r.xyz").write_text("x")
        assert read_events(tmp_path / "r.xyz") is stream and KNOWN_FORMATS[".xyz"] == "a test format"
    finally:
        FORMATS.unregister(".xyz")
    assert ".xyz" not in KNOWN_FORMATS


def test_prediction_formats_are_a_registry():
    assert formats() == ("h5", "csv", "npz") and suffixes()[".hdf5"] == "h5"

    class TsvWriter(CsvPredictionWriter):
        suffixes = (".tsv",)

    WRITERS.register("tsv", TsvWriter)
    try:
        assert resolve_format("a.tsv", None) == "tsv" and resolve_format(None, "TSV") == "tsv"
    finally:
        WRITERS.unregister("tsv")
    with pytest.raises(ValueError, match=r"format: expected one of \('h5', 'csv', 'npz'\), got 'tsv'"):
        resolve_format(None, "tsv")
