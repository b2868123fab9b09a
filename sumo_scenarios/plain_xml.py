"""A network as plain SUMO sources (nodes, edges, connections, traffic lights) in memory,
written to the .nod/.edg/.con XML files that netconvert reads."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class PlainNetwork:
    """Elements as attribute dicts, in the order they were added."""

    nodes: list[dict] = field(default_factory=list)
    edges: list[dict] = field(default_factory=list)
    connections: list[dict] = field(default_factory=list)
    roundabouts: list[dict] = field(default_factory=list)

    def node(self, id: str, x: float, y: float, **attrs) -> None:
        self.nodes.append({"id": id, "x": f"{x:.2f}", "y": f"{y:.2f}", **attrs})

    def edge(self, id: str, src: str, dst: str, lanes: int, speed: float, shape=None, **attrs) -> None:
        e = {"id": id, "from": src, "to": dst, "numLanes": str(lanes), "speed": f"{speed:.2f}", **attrs}
        if shape is not None:
            e["shape"] = " ".join(f"{x:.2f},{y:.2f}" for x, y in shape)
        self.edges.append(e)

    def connection(self, src: str, dst: str, from_lane: int, to_lane: int) -> None:
        self.connections.append({"from": src, "to": dst, "fromLane": str(from_lane), "toLane": str(to_lane)})

    def write(self, folder: Path) -> dict[str, Path]:
        """Write the plain files; returns netconvert's option -> file for those written."""
        folder.mkdir(parents=True, exist_ok=True)
        files = {"--node-files": folder / "net.nod.xml", "--edge-files": folder / "net.edg.xml"}
        _write(files["--node-files"], "nodes", [("node", n) for n in self.nodes])
        _write(files["--edge-files"], "edges",
               [("edge", e) for e in self.edges] + [("roundabout", r) for r in self.roundabouts])
        if self.connections:
            files["--connection-files"] = folder / "net.con.xml"
            _write(files["--connection-files"], "connections", [("connection", c) for c in self.connections])
        return files


def xml_attributes(attrs: dict) -> str:
    """`k="v" ...`, each value quoted and escaped for an XML attribute."""
    # imported here, not at the top: with it come urllib, http and ssl, which every
    # command's --help would load through the scenario catalogue (benchmarks/bench_cli.py)
    from xml.sax.saxutils import quoteattr

    return " ".join(f"{k}={quoteattr(v)}" for k, v in attrs.items())


def _write(path: Path, root: str, elements: list[tuple[str, dict]]) -> None:
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', f"<{root}>"]
    for tag, attrs in elements:
        lines.append(f"    <{tag} {xml_attributes(attrs)}/>")
    lines.append(f"</{root}>")
    path.write_text("\n".join(lines) + "\n")


def arc(cx: float, cy: float, r: float, a0: float, a1: float, points: int = 8,
        max_spacing_m: float | None = None) -> list[tuple[float, float]]:
    """points + 1 points on a circle of radius r (m) from angle a0 to a1 (rad,
    counter-clockwise); more where needed to keep them at most max_spacing_m apart."""
    if a1 <= a0:
        a1 += 2 * math.pi
    if max_spacing_m is not None:
        points = max(points, math.ceil(r * (a1 - a0) / max_spacing_m))
    return [(cx + r * math.cos(a0 + (a1 - a0) * i / points), cy + r * math.sin(a0 + (a1 - a0) * i / points))
            for i in range(points + 1)]
