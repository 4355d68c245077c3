import pytest

from jobs.params import InvalidParams, JobParams, parse_params


def test_defaults_match_the_pipeline_defaults() -> None:
    params = parse_params(None)
    assert params == JobParams() == parse_params("  ") == parse_params("{}")
    assert params.pipeline_kwargs() == {
        "strategy": "auto", "units": "mm", "thickness_scale": 1.0, "target_faces": 3000,
        "min_island_volume_fraction": 0.005, "fea_order": 1, "fea_element_size_mm": None,
        "mat_method": "shrinking_ball",
    }


def test_valid_values_round_trip() -> None:
    params = parse_params('{"strategy": "faceted", "units": "in", "target_faces": 500,'
                          ' "fea_order": 2, "fea_element_size_mm": 2.5}')
    assert params.strategy == "faceted" and params.units == "in"
    assert JobParams.model_validate(params.model_dump(mode="json")) == params


@pytest.mark.parametrize(
    "raw, field",
    [
        ('{"strategy": "magic"}', "strategy"),
        ('{"units": "furlong"}', "units"),
        ('{"thickness_scale": 0}', "thickness_scale"),
        ('{"thickness_scale": "NaN"}', "thickness_scale"),
        ('{"target_faces": 2}', "target_faces"),
        ('{"target_faces": 10.5}', "target_faces"),
        ('{"target_faces": "1000"}', "target_faces"),
        ('{"fea_order": 3}', "fea_order"),
        ('{"fea_element_size_mm": -1}', "fea_element_size_mm"),
        ('{"tickness_scale": 1.2}', "tickness_scale"),
    ],
)
def test_field_errors_name_the_field(raw: str, field: str) -> None:
    with pytest.raises(InvalidParams) as info:
        parse_params(raw)
    assert [field] in [d["loc"] for d in info.value.details]
    assert field in info.value.message


@pytest.mark.parametrize("raw", ["{not json", "[1, 2]", '"faceted"', b"\xff\xfe"])
def test_malformed_json_is_refused(raw: str | bytes) -> None:
    with pytest.raises(InvalidParams):
        parse_params(raw)


def test_schema_does_not_import_the_pipeline() -> None:
    import subprocess
    import sys

    code = "import sys, jobs.params, jobs.settings, jobs.ledger, jobs.storage, jobs.queue; " \
           "print(any(m == 'pipeline' or m.startswith('pipeline.') for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
