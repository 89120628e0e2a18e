import pytest

from services.vision.features import DetectorError, make_detector


@pytest.mark.parametrize("name,params,needle", [
    ("SURF", {"hessian_threshold": -1}, "hessian_threshold must be a finite number"),
    ("SURF", {"no_such_option": 1}, "SURF does not accept parameters"),
    ("SIFT", {"nfeatures": "many"}, "SIFT does not accept parameters"),
])
def test_bad_detector_parameters_are_one_typed_error(name, params, needle):
    with pytest.raises(DetectorError, match=needle):
        make_detector(name, **params)
