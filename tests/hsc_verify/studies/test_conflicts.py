"""The conflict study of conflicts.md as data (:mod:`hsc_verify.studies.conflict_forms`,
:mod:`hsc_verify.studies.conflicts`).

Oracles: the table of conflicts.md (forms, agents, keys, severities, the run
count of the full study), refusals of bad settings, and the premise of the
deduplication (an explicit no-conflict configuration is the base run bit for bit).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hsc_verify.config import ConfigError
from hsc_verify.studies.conflict_forms import FORMS, METRICS, StudySettings, form_by_name
from hsc_verify.studies.conflicts import plan_variants


def test_forms_are_the_table_of_the_spec() -> None:
    got = {f.name: (f.agent, f.key, f.severities) for f in FORMS}
    assert got == {
        "narrow_perception": ("automation", "perception.automation.offset_scale",
                              (1.0, 0.75, 0.5, 0.25)),
        "wide_perception": ("automation", "perception.automation.offset_scale",
                            (1.0, 1.25, 1.5)),
        "late_swerve": ("automation", "perception.automation.x_shift", (0, 10, 20, 30)),
        "early_swerve": ("automation", "perception.automation.x_shift", (0, -10, -20, -30)),
        "late_detection_automation": ("automation", "perception.automation.detect_distance",
                                      (None, 60, 40, 25)),
        "late_detection_human": ("human", "perception.human.detect_distance",
                                 (None, 60, 40, 25)),
        "reaction_delay_human": ("human", "perception.human.delay", (0, 0.2, 0.4, 0.8)),
        "kick_back": ("road", "disturbance.amplitude", (0, 2, 5, 10)),
        "crosswind_gust": ("road", "disturbance.amplitude", (0, 1000, 2000, 4000)),
    }
    kb, cw = form_by_name("kick_back"), form_by_name("crosswind_gust")
    assert kb.overrides(2) == {"disturbance.amplitude": 5.0, "disturbance.kind": "torque",
                               "disturbance.start": 4.0, "disturbance.duration": 0.3}
    assert cw.overrides(3)["disturbance.duration"] == 1.0
    assert cw.overrides(3)["disturbance.start"] == 3.5
    assert all(f.overrides(0) == {} for f in FORMS)  # no conflict: the base run
    late = form_by_name("late_detection_human")
    assert (late.label(0), late.label(1), late.value(0)) == ("none", "60 m", math.inf)
    assert late.label(9) == "" and math.isnan(late.value(9))
    assert set(METRICS) >= {"collision", "min_clearance", "int_abs_tau_t", "max_abs_tau_t",
                            "rms_lat_err_human", "final_w_AR", "max_nash_gap",
                            "detected_at_X_human", "detected_at_X_automation"}


def test_the_full_study_is_27_configurations_and_405_runs() -> None:
    st = StudySettings()
    variants, groups, cell = plan_variants(st)
    assert len(variants) == 27 and groups.count("base") == 1
    assert len(variants) * len(st.modes) * len(st.policies) == 405
    assert np.all(cell[:, 0] == 0)  # every form's no-conflict cell is the shared run
    assert cell[st.forms.index("wide_perception"), 3] == -1  # the 3-severity form's padding
    assert len(set(cell[cell > 0].tolist())) == 26


@pytest.mark.parametrize("kw", [{"forms": ("sideways",)}, {"modes": ("fast",)},
                                {"policies": ("oracle",)}, {"severities": (4,)},
                                {"forms": ()}, {"backend": "threads"},
                                {"severities": (0, 0)}])
def test_settings_refuse_bad_values(kw: dict) -> None:
    with pytest.raises(ConfigError):
        StudySettings(**kw)


def test_explicit_no_conflict_settings_are_the_shared_base_run(cfg) -> None:
    """The premise of the deduplication (conflicts.md property 1): each form's severity 0
    written out explicitly (with the disturbance's kind and window) is the base run bit
    for bit."""
    from hsc_verify.studies.conflicts import run_group

    explicit = [tuple(sorted({f.key: f.severities[0], **dict(f.extra)}.items())) for f in FORMS]
    res = run_group(dict(cfg.values), "neutral", [(), *explicit], ["fixed"], 0.2, None)
    assert res[0] == "ok"
    values = res[1][:, 0, :]  # (configuration, metric)
    for f, row in zip(FORMS, values[1:], strict=True):
        np.testing.assert_array_equal(row, values[0], err_msg=f.name)
