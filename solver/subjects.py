"""The paper's four subjects as stepping presets (Kudoh, Komura and Ikeuchi).

Each subject's mean ratio of stepping angle to lean angle at foot contact, ``alpha_c / theta_c``
(Table 1), and mean landing-leg stiffness ``k_b`` (Fig. 4, N/m), with their standard deviations
over the subject's pushes; ``average`` is the paper's total over all four subjects, the
:class:`.step_config.StepConfig` defaults. The two were measured independently: a subject's pair is
one person's, not a fitted combination.
"""

from dataclasses import dataclass, replace

from .errors import InvalidInputError
from .step_config import StepConfig  # plain data too: the panel reads these without MuJoCo


@dataclass(frozen=True)
class SubjectPreset:
    """One subject's stepping parameters: ``alpha_ratio`` (alpha_c / theta_c) and
    ``leg_stiffness`` (k_b, N/m), each the paper's mean, with its standard deviation."""

    name: str
    alpha_ratio: float
    alpha_ratio_std: float
    leg_stiffness: float
    leg_stiffness_std: float

    def values(
        self, alpha_ratio: float | None = None, leg_stiffness: float | None = None
    ) -> tuple[float, float]:
        """``(alpha_ratio, leg_stiffness)``: each given value, else this subject's (a command
        line's explicit flags over its ``--subject``)."""
        return (
            self.alpha_ratio if alpha_ratio is None else alpha_ratio,
            self.leg_stiffness if leg_stiffness is None else leg_stiffness,
        )

    def step_config(self, base: StepConfig | None = None) -> StepConfig:
        """``base`` (default: :class:`StepConfig`'s defaults) with this subject's ratio and
        stiffness."""
        return replace(
            base or StepConfig(), alpha_ratio=self.alpha_ratio, leg_stiffness=self.leg_stiffness
        )


#: By name: ``average`` and ``1`` to ``4`` (the paper's subject numbers).
PAPER_SUBJECTS: dict[str, SubjectPreset] = {
    p.name: p
    for p in (
        SubjectPreset("average", 1.20, 0.256, 18.5e3, 7.54e3),
        SubjectPreset("1", 1.29, 0.215, 25.1e3, 5.43e3),
        SubjectPreset("2", 1.07, 0.221, 17.9e3, 7.03e3),
        SubjectPreset("3", 1.30, 0.167, 12.7e3, 4.24e3),
        SubjectPreset("4", 1.16, 0.300, 13.5e3, 4.33e3),
    )
}


def subject_preset(name: str) -> SubjectPreset:
    """The preset called ``name`` (``average``, ``1``-``4``; ``subject 2`` and ``subject2`` are
    read as ``2``). Raises :class:`InvalidInputError` naming the choices for any other name."""
    key = str(name).strip().lower().removeprefix("subject").strip()
    if key not in PAPER_SUBJECTS:
        raise InvalidInputError(
            f"unknown subject {name!r}: choose one of {', '.join(PAPER_SUBJECTS)}"
        )
    return PAPER_SUBJECTS[key]
