import pytest

from skinviz.params import FurrowParams, InterpolationParams, ParameterError, ProjectionParams, ShadingParams


@pytest.mark.parametrize(
    "cls,name,bad,lo,hi",
    [
        (FurrowParams, "scale", 2.5, 0.5, 2.0),
        (FurrowParams, "noise", -0.1, 0.0, 1.0),
        (FurrowParams, "bump", 1.5, 0.0, 1.0),
        (ShadingParams, "melanin", 1.2, 0.0, 1.0),
        (ShadingParams, "blood", -1, 0.0, 1.0),
        (ShadingParams, "specular", 2, 0.0, 1.0),
        (ShadingParams, "shininess", 200, 0.0, 128.0),
        (ProjectionParams, "resolution", 16384, 64, 8192),
        (ProjectionParams, "resolution", 32, 64, 8192),
    ],
)
def test_out_of_range_names_parameter_value_and_range(cls, name, bad, lo, hi):
    with pytest.raises(ParameterError) as e:
        cls(**{name: bad})
    msg = str(e.value)
    assert f"{cls.__name__}.{name}" in msg and repr(bad) in msg and f"[{lo}, {hi}]" in msg


def test_nan_and_wrong_types_rejected():
    with pytest.raises(ParameterError, match="out of range"):
        FurrowParams(scale=float("nan"))
    with pytest.raises(ParameterError, match="not a number"):
        FurrowParams(scale="big")
    with pytest.raises(ParameterError, match="not an integer"):
        ProjectionParams(resolution=512.5)
    with pytest.raises(ParameterError, match="true or false"):
        InterpolationParams(tangent_projection=1)
    with pytest.raises(ParameterError, match="not one of"):
        ShadingParams(lighting="phong")
    with pytest.raises(ParameterError, match="zero vector"):
        ProjectionParams(axis=(0, 0, 0))


def test_params_are_frozen_and_replace_validates():
    p = FurrowParams()
    with pytest.raises(AttributeError):
        p.scale = 1.5  # type: ignore[misc]
    assert p.replace(scale=1.5).scale == 1.5
    with pytest.raises(ParameterError, match="out of range"):
        p.replace(scale=9)
    with pytest.raises(ParameterError, match="no parameter sclae"):
        p.replace(sclae=1.0)


def test_edges_of_ranges_accepted():
    ShadingParams(melanin=0, blood=1, specular=1, shininess=128)
    FurrowParams(scale=0.5)
    FurrowParams(scale=2)
    ProjectionParams(resolution=64, margin=0)
    ProjectionParams(resolution=8192)
