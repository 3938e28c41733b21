"""Plant sets: sampling, templates, model lists, measured data, disk uncertainty (eq. 3.8)."""

import control
import numpy as np
import pytest

from qftsynth.errors import InputError
from qftsynth.plants import PlantSet


def test_parametric_grid_contains_vertices_and_nominal():
    ps = PlantSet.from_expression(
        "k*a/(s*(s+a))", {"k": [1, 10], "a": [1, 10]}, samples=4, random=7, seed=3
    )
    names, pts = ps.parameter_values()
    assert ps.size == 1 + 16 + 7
    for corner in [(1, 1), (1, 10), (10, 1), (10, 10)]:
        assert any(np.allclose(row, corner) for row in pts)
    assert np.allclose(pts[ps.nominal_index], [1, 1])  # default nominal: lower corner
    again = PlantSet.from_expression(
        "k*a/(s*(s+a))", {"k": [1, 10], "a": [1, 10]}, samples=4, random=7, seed=3
    )
    np.testing.assert_array_equal(pts, again.parameter_values()[1])


def test_templates_equal_python_control_members():
    ps = PlantSet.from_expression(
        "k/((s+a)*(s+b))", {"k": [1, 10], "a": [1, 5], "b": 20}, samples=3
    )
    w = np.logspace(-1, 2, 30)
    T = ps.response(w)
    for i, tf in enumerate(ps.transfer_functions()):
        np.testing.assert_allclose(T[i], tf(1j * w), rtol=1e-12)


def test_model_list_accepts_strings_and_lti():
    ss = control.ss(control.tf([2.0], [1.0, 3.0, 0.0]))
    ps = PlantSet.from_models(["1/(s*(s+1))", ss], names=["el5", "el30"], nominal=1)
    w = np.array([0.3, 3.0])
    R = ps.response(w)
    np.testing.assert_allclose(R[0], 1 / (1j * w * (1j * w + 1)))
    np.testing.assert_allclose(R[1], 2 / (1j * w * (1j * w + 3)))
    np.testing.assert_allclose(ps.nominal_response(w), R[1])
    assert ps.rational_models()[1].ss is not None


def test_frd_from_csv_roundtrip_and_interpolation(tmp_path):
    w = np.logspace(-1, 1, 40)
    P1 = 1 / (1j * w + 1)
    P2 = 2 / (1j * w + 2)
    f = tmp_path / "m.csv"
    rows = ["omega,p1_re,p1_im,p2_re,p2_im"] + [
        f"{a},{b.real},{b.imag},{c.real},{c.imag}" for a, b, c in zip(w, P1, P2, strict=True)
    ]
    f.write_text("# measured\n" + "\n".join(rows) + "\n")
    ps = PlantSet.from_csv(f)
    assert ps.size == 2 and ps.kind == "frd"
    np.testing.assert_allclose(ps.response(w), np.vstack([P1, P2]), rtol=1e-10)
    mid = np.sqrt(w[10] * w[11])
    assert abs(ps.response([mid])[0, 0] - 1 / (1j * mid + 1)) < 1e-3
    with pytest.raises(InputError):
        ps.response([100.0])


def test_frd_csv_errors_name_the_file(tmp_path):
    f = tmp_path / "bad.csv"
    f.write_text("omega,re\n1,2\n3,4\n")
    with pytest.raises(InputError, match="bad.csv"):
        PlantSet.from_csv(f)


def test_disk_boundary_points_eq_3_8():
    ps = PlantSet.from_disk("200/(s*(s+3))", "(1.59*s+1)/(0.32*s+1)", points=36)
    w = np.array([0.5, 2.0, 20.0])
    R = ps.response(w)
    P0 = 200 / (1j * w * (1j * w + 3))
    W = (1.59j * w + 1) / (0.32j * w + 1)
    np.testing.assert_allclose(R[0], P0)
    np.testing.assert_allclose(np.abs(R[1:] - P0), np.abs(P0 * W) * np.ones((36, 1)))


def test_interval_errors():
    with pytest.raises(InputError, match="lo > hi"):
        PlantSet.from_expression("k/s", {"k": [2, 1]})
    with pytest.raises(InputError, match="params.a"):
        PlantSet.from_expression("k/(s+a)", {"k": 1})
    with pytest.raises(InputError, match="not finite"):
        PlantSet.from_expression("k/s", {"k": [1, float("inf")]})


@pytest.mark.parametrize(
    ("expr", "params", "key"),
    [
        # the coefficients of 1/(s/c + 1) at c = 0 are those of 0/s: only its value shows it
        ("1/(s/c + 1)", {"c": [0, 4]}, "params.c"),
        ("k/(s*(s/a + 1))", {"k": [1, 2], "a": [0, 5]}, "params.a"),
        # zero inside the interval, not at an end; the key names the cause, not the first name
        ("k/((s/a + 1)*(s/b + 1))", {"k": [1, 2], "a": [-1, 1], "b": [1, 2]}, "params.a"),
        # only a vertex (a = b) is undefined
        ("1/(s/(a - b) + 1)", {"a": [1, 2], "b": [2, 3]}, "params.a"),
        ("1/(s*a)", {"a": 0}, "params"),
    ],
)
def test_a_family_undefined_somewhere_in_its_box_is_refused(expr, params, key):
    with pytest.raises(InputError, match="undefined") as err:
        PlantSet.from_expression(expr, params)
    assert err.value.key == key


def test_a_family_with_a_zero_member_is_a_family():
    # c/(s + c) at c = 0 is the zero plant, defined; and a pole on a test point is no reason
    assert PlantSet.from_expression("c/(s + c)", {"c": [0, 4]}).size > 1
    assert PlantSet.from_expression("1/(s^2 + a)", {"a": [0, 0.5]}).size > 1
