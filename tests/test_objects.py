"""The shared object table: the paper's 24 training and 6 test objects."""

import numpy as np
import pytest

from ksyn_runtime.objects import OBJECTS, TEST_OBJECTS, TRAINING_OBJECTS, get_object


def test_paper_sets():
    assert len(TRAINING_OBJECTS) == 24 and len(TEST_OBJECTS) == 6
    assert {"bulb", "lemon", "spray"} <= set(TRAINING_OBJECTS)
    assert set(TEST_OBJECTS) == {"glass", "cup", "conditioner", "honey", "tic_tac", "food_supplement"}


def test_extent_of_a_can():
    np.testing.assert_allclose(get_object("coke_can").extent_m, [0.066, 0.066, 0.122])
    assert get_object("bulb").height_m == pytest.approx(0.084)


def test_every_object_rests_on_the_table_and_its_shape_spans_the_catalogue_size():
    from ksyn_sim.shapes import SHAPES, bounds_m

    assert set(SHAPES) == set(OBJECTS)
    for obj in OBJECTS.values():
        lo, hi = bounds_m(obj.name)
        assert lo[2] == pytest.approx(0.0, abs=1e-9), obj.name
        np.testing.assert_array_equal(hi - lo, obj.extent_m)      # exactly: the size is the shape's


def test_unknown_object_lists_names():
    with pytest.raises(ValueError, match="unknown object 'lamp'; known: ball, biscuit"):
        get_object("lamp")
