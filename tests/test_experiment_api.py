"""The public surface of the experiment modules is pinned."""

import importlib

import pytest

SURFACE = {
    "pairs_cl.sequence": ["Frame", "Pair", "Sequence", "PAIRINGS", "from_patterns",
                          "from_folder", "from_list", "from_paths", "sequence_from_args",
                          "read_frame", "file_hash"],
    "pairs_cl.batch": ["process_sequence", "SequenceReport", "provenance_attrs",
                       "warn_mostly_invalid", "pair_errors"],
    "pairs_cl.store": ["ResultStore", "is_store", "open_store", "iter_pairs", "remove_store",
                       "STORE_TITLE", "PAIR_QUALITY"],
    "pairs_cl.units": ["Scaling", "PlaneCalibration", "apply_scaling", "parse_scale",
                       "scaling_of", "from_json", "scaling_from_dict", "scaling_table",
                       "load_scaling",
                       "load_camera", "SCALE_KEYS", "CALIBRATION_KEYS"],
    "pairs_cl.distributed": ["EnginePlugin", "process_sequence_distributed", "PLUGIN_NAME",
                             "register_engine", "process_arrays", "process_frames",
                             "StereoWork", "unregister_engine"],
    "pairs_cl.plot": ["plot_result", "result_figure", "PlotOptions", "QUANTITIES", "AXES",
                      # the pieces the GUI's in-place Vis plot draws with
                      "PlotView", "plot_view", "quantity_of", "colour_limits",
                      "colour_kwargs", "arrow_layout", "ArrowLayout", "reference_arrow",
                      "flag_states", "label_flag_colourbar", "nice_ceil", "STATES",
                      "STATE_COLOURS"],
    "pairs_cl.derived": ["velocity_gradient", "vorticity", "divergence", "shear_strain",
                         "strain_rate", "q_criterion", "swirling_strength", "add_derived",
                         "DERIVED"],
    "pairs_cl.statistics": ["RunningStats", "INVALID_FLAGS", "sequence_statistics"],
    "pairs_cl.export": ["FORMATS", "export", "read_openpiv", "read_pivlab", "read_pairs",
                        "open_result", "format_for"],
}


@pytest.mark.parametrize("module", sorted(SURFACE))
def test_all_pinned(module):
    mod = importlib.import_module(module)
    assert sorted(mod.__all__) == sorted(SURFACE[module])
    for name in mod.__all__:
        assert hasattr(mod, name)
