"""The friction study's settings (:mod:`hsc_verify.studies.friction`): refusals, run count."""

from __future__ import annotations

import pytest

from hsc_verify.config import ConfigError
from hsc_verify.studies.friction import FrictionSettings


@pytest.mark.parametrize(("kw", "key"), [
    ({"mus": (0.0,)}, "--mus"), ({"mus": ()}, "--mus"), ({"mus": (0.3, 0.3)}, "--mus"),
    ({"speeds": (500.0,)}, "--speeds"), ({"modes": ("sport",)}, "--modes"),
    ({"predictions": ("quadratic",)}, "--predictions"), ({"solver": "exact"}, "--solver"),
    ({"gap_every": 0}, "nlgame.gap_every"), ({"backend": "mpi"}, "--backend"),
])
def test_settings_refuse_in_one_line(kw: dict, key: str) -> None:
    with pytest.raises(ConfigError) as ei:
        FrictionSettings(**kw)
    assert ei.value.key == key and "\n" not in str(ei.value)


def test_default_grid_and_run_count() -> None:
    st = FrictionSettings()
    assert st.n_runs == len(st.mus) * len(st.speeds) * 3 * 2 == 84
    assert min(st.mus) == 0.1 and max(st.speeds) == 30.0
