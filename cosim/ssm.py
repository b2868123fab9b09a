"""SUMO's surrogate-safety device (TTC, DRAC, PET): options and a streaming reader of its log.

The thresholds are the usual ones (docs/conflicts-whatif.md); SUMO logs an encounter as a conflict when
any measure crosses its threshold, and the thresholds travel with every output.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd

SSM_THRESHOLDS = {"TTC": 1.5, "DRAC": 3.4, "PET": 1.0}      # s, m/s^2, s
SSM_RANGE_M = 50.0
SSM_COLUMNS = ("ego", "foe", "begin_s", "end_s", "min_ttc_s", "min_ttc_time_s", "max_drac_mps2", "max_drac_time_s",
               "pet_s", "pet_time_s")


def ssm_options(log: Path) -> list[str]:
    """The SUMO options that equip every vehicle with the device and log to `log`."""
    return ["--device.ssm.probability", "1", "--device.ssm.measures", " ".join(SSM_THRESHOLDS),
            "--device.ssm.thresholds", " ".join(str(v) for v in SSM_THRESHOLDS.values()),
            "--device.ssm.range", str(SSM_RANGE_M), "--device.ssm.trajectories", "false",
            "--device.ssm.file", str(log)]


def _value(el: ET.Element | None, key: str) -> float:
    if el is None:
        return np.nan
    try:
        return float(el.get(key))
    except (TypeError, ValueError):   # SUMO writes NaN or leaves a measure out
        return np.nan


def read_ssm(log: Path) -> pd.DataFrame:
    """One row per logged conflict (SSM_COLUMNS; times in SUMO seconds), read element by
    element so that a long run's log is never held whole."""
    rows = []
    for _, el in ET.iterparse(log, events=("end",)):
        if el.tag != "conflict":
            continue
        ttc, drac, pet = el.find("minTTC"), el.find("maxDRAC"), el.find("PET")
        rows.append((el.get("ego"), el.get("foe"), float(el.get("begin")), float(el.get("end")),
                     _value(ttc, "value"), _value(ttc, "time"), _value(drac, "value"), _value(drac, "time"),
                     _value(pet, "value"), _value(pet, "time")))
        el.clear()
    return pd.DataFrame(rows, columns=list(SSM_COLUMNS))


def ssm_flags(pairs: pd.DataFrame, ssm: pd.DataFrame, frame_dt_s: float, horizon_frames: int) -> pd.Series:
    """Per scored pair (SUMO ids track_a / track_b, frame): did SUMO's device log a measure
    past its threshold for these two within the pair's horizon?"""
    if ssm.empty or pairs.empty:
        return pd.Series(False, index=pairs.index)
    events = []
    for measure, value, time, past in (("TTC", "min_ttc_s", "min_ttc_time_s", np.less),
                                       ("DRAC", "max_drac_mps2", "max_drac_time_s", np.greater),
                                       ("PET", "pet_s", "pet_time_s", np.less)):
        hit = ssm[past(ssm[value].to_numpy(float), SSM_THRESHOLDS[measure])]
        events.append(hit[["ego", "foe", time]].set_axis(["a", "b", "t"], axis=1))
    events = pd.concat(events)
    events = pd.concat([events, events.rename(columns={"a": "b", "b": "a"})])
    key = pairs[["track_a", "track_b", "frame"]].reset_index().merge(
        events, left_on=["track_a", "track_b"], right_on=["a", "b"], how="inner")
    t0 = key["frame"] * frame_dt_s
    inside = (key["t"] > t0) & (key["t"] <= t0 + horizon_frames * frame_dt_s)
    flagged = set(key.loc[inside, "index"])
    return pd.Series(pairs.index.isin(flagged), index=pairs.index)
