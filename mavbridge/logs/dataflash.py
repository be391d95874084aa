"""The ArduPilot dataflash (.bin) reader (pymavlink's DFReader).

Position: XKF1 PN, PE, PD (m, NED; the lowest core C), else NKF1 PN, PE, PD, else POS Lat, Lng
(deg) against the first fix and RelHomeAlt (m) as z; yaw: ATT.Yaw (deg); their targets:
ATT.DesRoll, DesPitch, DesYaw (deg), and CTUN.ThO (throttle out, 0..1) as their thrust; the
position controller's target PSCN/PSCE/PSCD and MODE/ARM (:mod:`mavbridge.logs.targets`).
"""
from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mavwire import frames
from .geodesy import geodetic_to_local_enu
from .quiet import quiet
from .records import (FLAG_GLOBAL, POSITION_SOURCES, LogData, PositionSamples, Targets,
                      YawSamples)
from .samples import (Rejects, rejected_positions, attitude_samples, ned_to_enu, no_position, psi_from_mavlink,
                      validate)
from .flight_state import dataflash_flight_state
from .targets import dataflash_targets

__all__ = ["read_dataflash", "DfRow"]


class DfRow(NamedTuple):
    """One dataflash record as read: ``TimeUS``, the values used, and ``extra`` (ATT: the
    DesRoll/DesPitch/DesYaw; XKF1/NKF1: the core C; POS: whether RelHomeAlt is there)."""

    t_us: int
    values: tuple
    extra: object = None


def read_dataflash(path: Path, position_source: str) -> LogData:
    from pymavlink import DFReader

    rej = Rejects()
    messages: Counter = Counter()
    rows: dict[str, list[DfRow]] = {"pos": [], "att": [], "ctun": []}
    thh: list = []   # CTUN.ThH (hover thrust estimate), identification only
    psc: dict[str, list] = {"PSCN": [], "PSCE": [], "PSCD": []}  # (TimeUS, TPN/TPE/TPD m)
    df_state: dict[str, list] = {"mode": [], "arm": []}
    reader = None
    err = None
    src = None
    with quiet() as captured:
        try:
            reader = DFReader.DFReader_binary(str(path))
        except Exception as e:
            err = e
        if reader is not None:
            have = {n for n, i in reader.name_to_id.items() if reader.counts[i]}
            choices = POSITION_SOURCES["dataflash"]
            if position_source == "auto":
                src = next((n for n in choices if n in have), None)
            else:
                src = position_source if position_source in have else None
            types = {"ATT", "CTUN", "PSCN", "PSCE", "PSCD", "MODE", "ARM"} | ({src} if src else set())
            try:
                while True:
                    m = reader.recv_match(type=types, strict=True)
                    if m is None:
                        break
                    name = m.get_type()
                    messages[name] += 1
                    try:
                        if name == "ATT":
                            rows["att"].append(DfRow(int(m.TimeUS), (float(m.Roll), float(m.Pitch), float(m.Yaw)),
                                                     (float(m.DesRoll), float(m.DesPitch), float(m.DesYaw))))
                        elif name in ("PSCN", "PSCE", "PSCD"):
                            psc[name].append(DfRow(int(m.TimeUS), (float(getattr(m, "TP" + name[-1])),)))
                        elif name == "MODE":
                            df_state["mode"].append(DfRow(int(m.TimeUS), (int(m.ModeNum),)))
                        elif name == "ARM":
                            df_state["arm"].append(DfRow(int(m.TimeUS), (int(m.ArmState),)))
                        elif name == "CTUN":
                            rows["ctun"].append(DfRow(int(m.TimeUS), (float(m.ThO),)))
                            if getattr(m, "ThH", None) is not None:
                                thh.append(DfRow(int(m.TimeUS), (float(m.ThH),)))
                        elif name == "POS":
                            rel = getattr(m, "RelHomeAlt", None)
                            rows["pos"].append(DfRow(int(m.TimeUS), (float(m.Lat), float(m.Lng),
                                                     float(m.Alt if rel is None else rel)), rel is not None))
                        else:  # XKF1 / NKF1
                            rows["pos"].append(DfRow(int(m.TimeUS), (float(m.PN), float(m.PE), float(m.PD)),
                                                     int(getattr(m, "C", 0))))
                    except (AttributeError, TypeError, ValueError):
                        rej.add("file", f"malformed {name} record")
            except Exception:  # the reader failing mid-file: keep what was read
                rej.add("file", "corrupted record")
    text = captured[0] if captured else ""
    if reader is None:
        raise ValueError(f"{path}: not a readable ArduPilot dataflash log ({type(err).__name__}: {err})")
    bad = text.count("bad header") + text.count("Skipped ") + text.count("Failed to parse")
    rej.add("file", "corrupted bytes skipped by the reader", bad)
    names = POSITION_SOURCES["dataflash"]
    if src is None:
        raise no_position(path, names if position_source == "auto" else [position_source], dict(messages))
    notes: list[str] = []
    origin = None

    att = rows["att"]
    k = validate("yaw", [r.t_us for r in att], [r.values for r in att], rej)
    att = [att[i] for i in k]
    yaw = YawSamples(np.array([r.t_us for r in att], dtype=np.int64),
                     psi_from_mavlink(np.radians(np.array([r.values for r in att], dtype=float).reshape(-1, 3))))

    prow = rows["pos"]
    n_read = len(prow)
    if src in ("XKF1", "NKF1") and prow:
        core = min(r.extra for r in prow)
        prow = [r for r in prow if r.extra == core]
        n_read = len(prow)
    k = validate("position", [r.t_us for r in prow], [r.values for r in prow], rej)
    prow = [prow[i] for i in k]
    if src == "POS":
        if prow:
            a = np.array([r.values for r in prow], dtype=float)
            up = a[:, 2] if prow[0].extra else a[:, 2] - a[0, 2]
            origin = {"lat": float(a[0, 0]), "lon": float(a[0, 1]),
                      ("rel_home_alt" if prow[0].extra else "alt"): float(a[0, 2])}
            pos = geodetic_to_local_enu(a[:, 0], a[:, 1], up, origin["lat"], origin["lon"])
        else:
            pos = np.zeros((0, 3))
        flags = np.full(len(prow), FLAG_GLOBAL, np.uint8)
        label = "POS (Lat, Lng about the first fix, flat earth; z = RelHomeAlt): no XKF1/NKF1"
        notes.append("position derived from POS (Lat, Lng) against the first fix "
                     "(flat-earth approximation): the log has no XKF1/NKF1")
    else:
        pos = ned_to_enu(np.array([r.values for r in prow], dtype=float).reshape(-1, 3))
        flags = np.zeros(len(prow), np.uint8)
        label = f"{src} (PN, PE, PD NED -> ENU{f', core {prow[0].extra}' if prow else ''})"
    position = PositionSamples(np.array([r.t_us for r in prow], dtype=np.int64), pos, flags)
    if not len(position):
        raise rejected_positions(path, n_read, src, rej)
    if not len(yaw):
        raise ValueError(f"{path}: no yaw data: the log has {src} but no usable ATT records")

    targets = None
    tt = yaw.t_us
    des = np.radians(np.array([r.extra for r in att], dtype=float).reshape(-1, 3))
    fin = np.isfinite(des).all(axis=1)
    rej.add("target", "non-finite field", int(np.count_nonzero(~fin)))
    thrust = np.full(len(att), math.nan)
    ct = rows["ctun"]
    kc = validate("target", [r.t_us for r in ct], [r.values for r in ct], rej)
    if kc:
        ct_t = np.array([ct[i].t_us for i in kc], dtype=np.int64)
        ct_v = np.array([ct[i].values[0] for i in kc], dtype=float)
        j = np.searchsorted(ct_t, tt, side="right") - 1
        ok = (j >= 0) & (tt - ct_t[np.maximum(j, 0)] <= 500_000)
        thrust[ok] = ct_v[j[ok]]
    if np.any(fin):
        d = des[fin]
        targets = Targets(tt[fin], d[:, 0], d[:, 1], np.asarray(frames.wrap_pi(d[:, 2]), dtype=float),
                          thrust[fin], "ATT.DesRoll/DesPitch/DesYaw (deg), CTUN.ThO as thrust")
    attitude = attitude_samples([r.t_us for r in att],
                                [tuple(math.radians(v) for v in r.values) for r in att],
                                "ATT Roll, Pitch, Yaw (deg, NED)")
    kh = validate("hover", [r.t_us for r in thh], [r.values for r in thh], Rejects())
    hover = ((np.array([thh[i].t_us for i in kh], dtype=np.int64),
              np.array([thh[i].values[0] for i in kh], dtype=float)) if kh else None)
    t_all = [r.t_us for n in rows for r in rows[n]]
    ptargets = dataflash_targets(psc, rej)  # before rej.as_dict(): it counts its rejections
    return LogData(path=path, format="dataflash", position_source=label,
                   yaw_source="ATT.Yaw (deg, NED)", time_base="TimeUS, us since boot", sysid=None,
                   t0_us=int(min(t_all)), t_end_us=int(max(t_all)), epoch_offset_us=None,
                   position=position, yaw=yaw, targets=targets, messages=dict(messages),
                   rejected=rej.as_dict(), notes=notes, origin=origin, attitude=attitude,
                   hover_thrust=hover, autopilot=3, position_targets=ptargets,
                   flight_state=dataflash_flight_state(df_state))
