"""Centres of long vehicles from the path their front bumper drove.

SUMO reports a vehicle's front bumper. Half a length behind it along the heading is
within 0.2 m of the lane for a car on the tightest ring here, but for trucks and buses it
is metres off on a curve. Their centre is therefore taken where the bumper was half a
length of driving ago.
"""

from __future__ import annotations

import numpy as np

# only vehicles at least this long pay for the path-based centre (about 3 us a vehicle a step)
PATH_CENTRE_MIN_LENGTH_M = 7.0


class BumperPaths:
    """Each long vehicle's recent front-bumper polyline, by SUMO id, covering its body."""

    def __init__(self) -> None:
        # per vehicle: arc length (m) along the bumper's polyline, and its x, y (m)
        self._paths: dict[str, tuple[list[float], list[float], list[float]]] = {}

    def __len__(self) -> int:
        return len(self._paths)

    def centre(self, vid: str, fx: float, fy: float, length: float, cx: float, cy: float) -> tuple[float, float]:
        """The centre (m) of vehicle `vid` with its front bumper at (fx, fy) this step: on
        the bumper's path half a `length` back.

        (cx, cy) is the centre half a length behind the bumper along the current heading.
        On the step a vehicle is first seen, the body is taken to lie straight behind it,
        so the path starts there. A vehicle often enters on a lane shorter than itself, its
        body still off the network. Without that start, the centre would follow the
        heading until the bumper had driven half a length, then step to the path: on an
        entry curve that step is metres, a 12 m/s jump for a bus."""
        path = self._paths.get(vid)
        if path is None:
            self._paths[vid] = ([-0.5 * length, 0.0], [cx, fx], [cy, fy])
            return cx, cy
        odo, px, py = path
        # arc length along the bumper's own polyline (SUMO's odometer also counts lateral
        # moves differently, and its increments need not match the bumper's displacement)
        odo.append(odo[-1] + float(np.hypot(fx - px[-1], fy - py[-1])))
        px.append(fx)
        py.append(fy)
        back = odo[-1] - 0.5 * length
        while len(odo) > 2 and odo[1] <= back:   # keep only the stretch the body covers
            del odo[0], px[0], py[0]
        return float(np.interp(back, odo, px)), float(np.interp(back, odo, py))

    def forget(self, vid: str) -> None:
        """Drop a vehicle's path (it teleported or was removed): it starts again if seen."""
        self._paths.pop(vid, None)

    def keep_only(self, present: set[str]) -> None:
        """Drop the paths of vehicles no longer in the simulation."""
        self._paths = {k: path for k, path in self._paths.items() if k in present}

    def clear(self) -> None:
        self._paths.clear()
