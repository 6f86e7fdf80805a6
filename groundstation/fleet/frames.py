"""The fleet's one frame: the payload source's local NED, and each vehicle's offset into it.

The runner, the controller and the log all work in the payload estimate's frame. A vehicle
whose local frame is that frame (motion capture, the mock with `--local-origins shared`) has
offset zero; a PX4 vehicle with GPS has its own EKF origin (its first fix), so its positions
are carried into the payload's frame by adding where its origin lies there, and its
setpoints back by subtracting it. `frames.origins` in the fleet file says which case holds;
in the `shared` case the vehicles' GPS origins, where they report one, must agree, so that
four separate frames are never flown as one.
"""

from __future__ import annotations

import itertools

import numpy as np

from groundstation.fleet.config import FleetConfig
from groundstation.geo import GeoOrigin

SHARED_ORIGIN_TOLERANCE_M = 0.3  # "shared" origins further apart than this are not shared


class FrameError(RuntimeError):
    """The vehicles' frames cannot be reconciled as the fleet file says; names who and why."""


def frame_offsets_ned_m(
    config: FleetConfig,
    vehicle_origins: list[GeoOrigin | None],
    payload_origin: GeoOrigin | None,
    grounded_down_m: list[float | None] | None = None,
) -> np.ndarray:
    """Where each vehicle's local origin lies in the payload's frame, shape (n, 3), NED m.

    `gps`: from every vehicle's and the payload source's GPS_GLOBAL_ORIGIN, all required;
    with `frames.heights = "ground"` the down offset instead puts each vehicle's local height
    as it stands on the ground (`grounded_down_m`, its local down position, None where it is
    not known to be on the ground) at the payload frame's 0.
    `shared`: zeros, after checking that the origins that were reported coincide."""
    names = [v.name for v in config.vehicles]
    if config.frames.origins == "gps":
        missing = [n for n, o in zip(names, vehicle_origins, strict=True) if o is None]
        missing += ["payload"] if payload_origin is None else []
        if missing:
            raise FrameError(
                f"{config.source}: frames.origins = 'gps' needs GPS_GLOBAL_ORIGIN from every "
                f"vehicle and the payload source; none from {', '.join(missing)}"
            )
        offsets = np.array([payload_origin.offset_ned_m(o) for o in vehicle_origins])
        if config.frames.heights == "ground":
            down = grounded_down_m or [None] * len(names)
            if off := [n for n, d in zip(names, down, strict=True) if d is None]:
                raise FrameError(
                    f"{config.source}: frames.heights = 'ground' needs every vehicle on the "
                    f"ground, disarmed, with a position, when the fleet connects; not "
                    f"{', '.join(off)}"
                )
            offsets[:, 2] = [-float(d) for d in down]
        return offsets
    known = [
        (n, o)
        for n, o in zip([*names, "payload"], [*vehicle_origins, payload_origin], strict=True)
        if o is not None
    ]
    for (name_a, a), (name_b, b) in itertools.combinations(known, 2):
        apart = float(np.linalg.norm(a.offset_ned_m(b)))
        if apart > SHARED_ORIGIN_TOLERANCE_M:
            raise FrameError(
                f"{config.source}: frames.origins = 'shared', but the local origins of "
                f"{name_a} and {name_b} lie {apart:.2f} m apart (allowed ≤ "
                f"{SHARED_ORIGIN_TOLERANCE_M} m): each has a frame of its own; set "
                "frames.origins = 'gps'"
            )
    return np.zeros((len(names), 3))
