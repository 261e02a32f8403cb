"""The paper's claims (Sec. 3.2.2 and 3.3.2), each one :class:`~mosaic_drake.experiments.claims.Claim`
registered on import: the Fig. 8 grid (7 R, alone and imitating the R = 0.001 teacher, from θ1 = π/12),
Fig. 6's runs (R = 0.0009, 0.001, 0.002 alone from π/6) and Fig. 7's (R = 0.002 from π/12, alone and
imitating the R = 0.002 teacher).

Three claims the paper states loosely are checked as its sentences say, and their earlier, looser
readings are kept beside them as ``-loose`` variants that are reported but not scored. The functions
the claims score with (:func:`pumps_before_swinging_up`, :func:`rate_rises`, :func:`stops_without_turning`)
are tested on cases taken from the paper's text. Two more, ``mechanism-kick-0.005`` and
``mechanism-trap-0.01``, measure what the study found behind the claims that fail under the literal
reading; they are reported, never scored.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Optional

import numpy as np

from .claims import Cell, Claim, Evidence, register_claim, two_proportion_z
from .config import PAPER_R_VALUES

#: The plant the paper's claims are about (a study of another plant does not score them).
PLANT = "acrobot"
#: The learner's start in Sec. 3.3.1 (θ1 = π/12) and the teachers' (θ1 = π/6, the Fig. 5 run): the
#: acrobot's imitation start and default start.
LEARNER_START = (math.pi / 12, 0.0, 0.0, 0.0)
TEACHER_START = (math.pi / 6, 0.0, 0.0, 0.0)
#: Fig. 8's teacher (Sec. 3.3.2) and Fig. 7's (Sec. 3.3.1), by torque cost.
FIG8_TEACHER_R, FIG7_TEACHER_R = 0.001, 0.002
FIG6_R = (0.0009, 0.001, 0.002)


def fig8(R: float, imitation: bool) -> Cell:
    # No start: the reading's learner start (the paper states none for Fig. 8), by default the
    # acrobot's imitation start, LEARNER_START.
    return Cell(R=R, teacher_R=FIG8_TEACHER_R if imitation else None)


def fig6(R: float) -> Cell:
    return Cell(R=R, start=TEACHER_START)


#: Fig. 7's learners (Sec. 3.3.1): of R = 0.002, as the teacher ("equivalent"), and of R = 0.0035
#: ("slightly different"), from π/12, alone and imitating the R = 0.002 teacher.
FIG7_R = (0.002, 0.0035)


def fig7(R: float = 0.002) -> dict:
    """Fig. 7's two cells of the learner of torque cost R: alone (False) and imitating (True)."""
    return {False: Cell(R=R, start=LEARNER_START), True: Cell(R=R, start=LEARNER_START, teacher_R=FIG7_TEACHER_R)}


#: The R = 0.002 learner's cells, the ones the figure shows (the first, alone, is the Fig. 8 cell).
FIG7 = fig7(0.002)
FIG8_CELLS = tuple(fig8(R, imitation) for R in PAPER_R_VALUES for imitation in (False, True))


def pumps_before_swinging_up(symbols: str) -> bool:
    """Fig. 6's pumping as the paper describes it: a 3 comes, and before the first 3 there are only 1s
    and 2s, starting 1-2, with at least two 2s (the two postures "alternated several times").
    ``1-2-1-2-1-3-4`` pumps; ``1-4-2-4-3`` (module 4, upright, acting at the bottom) does not."""
    tokens = symbols.split("-") if symbols else []
    if "3" not in tokens:
        return False
    before = tokens[:tokens.index("3")]
    return before[:2] == ["1", "2"] and set(before) <= {"1", "2"} and before.count("2") >= 2


def has_a_2_before_the_first_3(symbols: str) -> bool:
    """The looser reading of Fig. 6's pumping: any 2 before the first 3 (or anywhere without a 3)."""
    tokens = symbols.split("-") if symbols else []
    return "2" in tokens[:tokens.index("3") if "3" in tokens else len(tokens)]


def rate_rises(imitating: dict, alone: dict) -> Optional[bool]:
    """Whether imitation's rate is significantly above the rate alone (one-sided z > 1.645, 95 %); None
    where the rate alone is already 1, so it cannot rise (the claim is not tested there)."""
    if alone["successes"] == alone["trials"]:
        return None
    return two_proportion_z(imitating, alone) > 1.645


def stops_without_turning(turned: dict, reached: dict, teacher_turned: bool) -> bool:
    """Fig. 7: the teacher does not turn link 2 a full turn, most imitating learners reach the goal
    without one; ``turned``/``reached`` are per-trial flags {False: alone, True: imitating}. Most
    learners alone must reach the goal after a full turn. (The paper's "after link 1 swung up" orders
    the turn and the swing; the batched engine records no time of the turn, so that is not checked.)"""
    imitating, alone = fig7_fractions(turned, reached)
    return (not teacher_turned) and imitating > 0.5 and alone > 0.5


def fig7_fractions(turned: dict, reached: dict) -> tuple[float, float]:
    """The fractions of imitating learners that reach the goal without a full turn of link 2, and of
    learners alone that reach it after one (flags as in :func:`stops_without_turning`)."""
    imitating = np.mean([r and not t for t, r in zip(turned[True], reached[True])])
    alone = np.mean([r and t for t, r in zip(turned[False], reached[False])])
    return float(imitating), float(alone)


# --- the scores -----------------------------------------------------------------------------------

def _fails_alone(R):
    def score(evidence: Evidence) -> dict:
        alone = evidence.rate(fig8(R, False))
        return {"holds": alone["successes"] == 0, "margin": 1.0 - alone["rate"], "rate": alone["rate"],
                "ci": alone["ci"]}
    return score


def _rescues(evidence: Evidence) -> dict:
    rescued = [evidence.rate(fig8(R, True)) for R in (0.005, 0.01)]
    return {"holds": all(r["rate"] >= 0.5 for r in rescued), "margin": min(1.0, min(r["rate"] for r in rescued) / 0.5),
            "rates": [r["rate"] for r in rescued],
            "ci": [r["ci"] for r in rescued]}


_OTHERS = [R for R in PAPER_R_VALUES if R not in (0.005, 0.01)]


def _z(evidence: Evidence, R: float) -> float:
    return two_proportion_z(evidence.rate(fig8(R, True)), evidence.rate(fig8(R, False)))


def _raises_rate(evidence: Evidence) -> dict:
    rises = {f"{R:g}": rate_rises(evidence.rate(fig8(R, True)), evidence.rate(fig8(R, False))) for R in _OTHERS}
    tested = [v for v in rises.values() if v is not None]
    return {"holds": all(v is not False for v in rises.values()) and any(rises.values()),
            "margin": float(np.mean(tested)) if tested else 0.0, "per_R": rises,
            "z": {f"{R:g}": round(_z(evidence, R), 3) for R in _OTHERS}, "trials_per_cell": evidence.trials,
            "rates": {f"{R:g}": [evidence.rate(fig8(R, False))["rate"], evidence.rate(fig8(R, True))["rate"]]
                      for R in _OTHERS}}


def _raises_rate_loose(evidence: Evidence) -> dict:
    z = {R: _z(evidence, R) for R in PAPER_R_VALUES}
    return {"holds": all(v > -1.96 for v in z.values()), "z": {f"{R:g}": round(v, 3) for R, v in z.items()}}


def _faster(evidence: Evidence) -> dict:
    times = {f"{R:g}": [evidence.rate(fig8(R, False))["mean_time"], evidence.rate(fig8(R, True))["mean_time"]]
             for R in PAPER_R_VALUES}
    faster = {R: (imitating is not None) and (alone is None or imitating < alone)
              for R, (alone, imitating) in times.items()}
    counted = [v for R, v in faster.items() if R != "0.0001"]
    return {"holds": all(counted), "margin": float(np.mean(counted)), "per_R": faster, "mean_times": times}


def _fig7_flags(evidence: Evidence, R: float = 0.002):
    """Per trial of Fig. 7's two cells at R: a full turn of link 2 (an excursion of θ2 of 2π or more) and
    whether it reached the goal; and whether the teacher turned link 2 a full turn."""
    runs = {imitation: evidence.results(cell) for imitation, cell in fig7(R).items()}
    turned = {k: [r.excursion[1] >= 2 * math.pi for r in v] for k, v in runs.items()}
    reached = {k: [bool(r.success) for r in v] for k, v in runs.items()}
    teacher_turned = bool(np.ptp(evidence.teacher(FIG7_TEACHER_R).x[:, 1]) >= 2 * math.pi)
    return turned, reached, teacher_turned


def _fig7(R: float = 0.002):
    def score(evidence: Evidence) -> dict:
        turned, reached, teacher_turned = _fig7_flags(evidence, R)
        imitating, alone = fig7_fractions(turned, reached)
        margin = 0.0 if teacher_turned else (min(1.0, imitating / 0.5) + min(1.0, alone / 0.5)) / 2
        return {"holds": stops_without_turning(turned, reached, teacher_turned), "margin": margin,
                "teacher_turns": teacher_turned,
                "trials_per_cell": evidence.trials, "reached_without_turn_imitating": imitating,
                "reached_after_turn_alone": alone}
    return score


def _fig7_loose(evidence: Evidence) -> dict:
    turned, _, _ = _fig7_flags(evidence)
    alone, imitating = float(np.mean(turned[False])), float(np.mean(turned[True]))
    return {"holds": alone > 0.5 and imitating < 0.5, "full_turn_alone": alone, "full_turn_imitating": imitating}


def _pumping(test, with_trials: bool):
    def score(evidence: Evidence) -> dict:
        fractions = {f"{R:g}": float(np.mean([test(r.symbols or "") for r in evidence.results(fig6(R))]))
                     for R in FIG6_R}
        out = {"holds": all(v > 0.5 for v in fractions.values()),
               "margin": float(np.mean([min(1.0, v / 0.5) for v in fractions.values()])), "pumping_fraction": fractions}
        if with_trials:
            out["trials_per_cell"] = evidence.trials
        return out
    return score


def _kick(evidence: Evidence) -> dict:
    """R = 0.005 alone: the runs whose symbols start 1-4 (module 4, upright, acting first at the bottom)."""
    runs = evidence.results(fig8(0.005, False))
    starts = [(r.symbols or "").startswith("1-4") for r in runs]
    kicked = [r for r, k in zip(runs, starts) if k]
    others = [r for r, k in zip(runs, starts) if not k]
    share = len(kicked) / len(runs)
    return {"holds": share > 0.5, "margin": min(1.0, share / 0.5), "share_starting_1_4": share,
            "success_of_those": float(np.mean([r.success for r in kicked])) if kicked else None,
            "success_of_the_others": float(np.mean([r.success for r in others])) if others else None,
            "median_peak_torque_of_those": float(np.median([r.peak_torque for r in kicked])) if kicked else None,
            "trials_per_cell": evidence.trials}


def _trap(evidence: Evidence) -> dict:
    """R = 0.01 alone: the runs that end on module 2 (link 1 hanging, link 2 inverted) without the goal."""
    runs = evidence.results(fig8(0.01, False))
    share = float(np.mean([(r.symbols or "").split("-")[-1] == "2" and not r.success for r in runs]))
    return {"holds": share > 0.5, "margin": min(1.0, share / 0.5), "share_ending_on_2_without_goal": share,
            "trials_per_cell": evidence.trials}


# --- the declarations, in the order a reading lists them --------------------------------------------

def _register(claim: Claim) -> Claim:
    """Registers one of the paper's claims, as the acrobot's."""
    return register_claim(replace(claim, plant=PLANT))


for _R in (0.01, 0.005):
    _register(Claim(f"fails-alone-{_R:g}", f"no success without imitation at R = {_R:g}",
                    (fig8(_R, False),), _fails_alone(_R)))
_register(Claim("imitation-rescues", "with imitation, R = 0.005 and 0.01 succeed (rate ≥ 0.5 at both)",
                (fig8(0.005, True), fig8(0.01, True)), _rescues))
_register(Claim(
    "imitation-raises-rate", "at every other R where the rate alone is below 1, imitation raises it "
    "significantly (one-sided two-proportion z > 1.645; at least one such R)", FIG8_CELLS, _raises_rate,
    sentence="The success rate rises for any other parameter, meaning that imitation can provide more "
             "robust swing-up."))
_register(Claim("imitation-raises-rate-loose",
                "at every R the rate with imitation is not significantly below the rate alone",
                FIG8_CELLS, _raises_rate_loose, scored=False))
_register(Claim("imitation-faster", "mean time to goal shorter with imitation at every R but 0.0001 "
                "(the paper's exception)", FIG8_CELLS, _faster))
_register(Claim(
    "fig7-no-rotation", "the teacher does not turn link 2 a full turn; most of Fig. 7's imitating learners "
    "(R = 0.002 from π/12) reach the goal without a full turn; most alone reach it after one",
    tuple(FIG7.values()), _fig7(0.002),
    sentence="When started from an initial value of θ1 = π/12 without using imitation, link 2 slowly "
             "decreased its speed while rotating and came to rest at the inversion point after link 1 swung "
             "up. When observing and imitating the movement pattern …, link 2 came to rest at the inversion "
             "point without rotating after link 1 swung up."))
_register(Claim(
    "fig7-no-rotation-0.0035", "as fig7-no-rotation, for the paper's \"slightly different\" learner, R = 0.0035 "
    "from π/12 imitating the R = 0.002 teacher (the paper runs it and shows only R = 0.002)",
    tuple(fig7(0.0035).values()), _fig7(0.0035), scored=False,
    sentence="the authors then had the acrobot perform the swing-up task for R = 0.002 (equivalent) and "
             "R = 0.0035 (slightly different)."))
_register(Claim("fig7-no-rotation-loose",
                "most imitating Fig. 7 learners do not turn link 2 a full turn; most alone do",
                tuple(FIG7.values()), _fig7_loose, scored=False))
_register(Claim(
    "fig6-pumping", "at R = 0.0009, 0.001, 0.002 from π/6, most runs alternate the postures of modules 1 "
    "and 2 before the first 3: only 1s and 2s before it, starting 1-2, at least two 2s",
    tuple(fig6(R) for R in FIG6_R), _pumping(pumps_before_swinging_up, True),
    sentence="a posture in which the upper body and foot are raised (θ1 = 0, θ2 = 0) and a posture in "
             "which only the foot is lifted (θ1 = 0, θ2 = π) are alternated several times with R = 0.0009, "
             "0.001, and then a posture in which only the upper body is lifted (θ1 = π, θ2 = π) is "
             "implemented; the transition is 1-2-1-2-1-3-4-… (and 1-2-1-2-1-2-1-3-4-1-3-4 at R = 0.002)"))
_register(Claim("fig6-pumping-loose",
                "at R = 0.0009, 0.001, 0.002, most runs have a 2 anywhere before the first 3",
                tuple(fig6(R) for R in FIG6_R), _pumping(has_a_2_before_the_first_3, False), scored=False))

# What the study measured behind the claims that do not hold: reported beside them, never scored.
_register(Claim(
    "mechanism-kick-0.005", "at R = 0.005 alone most runs start 1-4: module 4 (upright, θ1 = π) takes over "
    "from the hanging start, where wrap(0 − π) = ±π puts its deviation at the jump, and kicks "
    "(about K_4,θ1·π); that kick is how R = 0.005 escapes the trap R = 0.01 stays in",
    (fig8(0.005, False),), _kick, scored=False))
_register(Claim(
    "mechanism-trap-0.01", "at R = 0.01 alone most runs end on module 2's posture (x_2 = (0, π): link 1 "
    "hanging, link 2 inverted) without reaching the goal",
    (fig8(0.01, False),), _trap, scored=False))
