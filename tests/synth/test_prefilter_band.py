"""The prefilter's window (S8) is fitted on a grid that covers its tracking band end to end.

``np.logspace`` can round its last point past the band's end (15 comes out as
15.000000000000004); ``Spec.in_band`` then dropped that point and the prefilter was fitted
without the band's end, which the checker does check."""

from __future__ import annotations

import numpy as np
import pytest

from qftsynth.specs import Spec
from qftsynth.synth.prefilter import band_grid


@pytest.mark.parametrize("band", [(0.0, 15.0), (0.1, 15.0), (0.3, 7.0), (1e-3, 123.456)])
def test_band_grid_ends_on_the_band_and_every_point_is_in_it(band):
    spec = Spec.from_mapping(
        {"kind": "tracking", "lower": "1/(s+1)", "upper": "2/(s+1)", "band": list(band)}
    )
    w = band_grid(spec, (0.01, 1000.0))
    assert w[-1] == band[1]
    assert w[0] == max(band[0], 0.01)
    assert bool(np.all(spec.in_band(w)))
    assert bool(np.all(np.diff(w) > 0))
