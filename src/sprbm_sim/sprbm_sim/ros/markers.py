"""visualization_msgs/MarkerArray of the mechanism in the fixed `world` frame (a sketch that needs
no URDF: robot_state.py publishes the robot itself), published by the simulator at a rate of
simulated time, so that a recorded bag opened in Foxglove's 3D panel shows the mechanism moving. Drawn from drawing.py, like the pictures.
A capture adds the target (a cylinder) and each contact's force on it (a line from the contact
point, CONTACT_SCALE m per N)."""
from __future__ import annotations

from .. import drawing
from . import topics as T
from ..topology import BUS

CONTACT_SCALE = 0.05            # m of a contact line per N of force


class MarkerPublisher:
    def __init__(self, node, model, rate_hz, dt):
        from visualization_msgs.msg import MarkerArray
        from .common import data_publisher, wanted
        self.wanted = wanted
        self.model = model
        self.every = max(1, int(round(1.0 / (rate_hz * dt)))) if rate_hz > 0 else 0
        self.pub = data_publisher(node, MarkerArray, T.MARKERS)

    def maybe_publish(self, k, q, stamp, scene=None):
        if self.every and k % self.every == 0 and self.wanted(self.pub):
            self.pub.publish(marker_array(self.model, q, stamp, scene))


def marker_array(model, q, stamp, scene=None):
    """The mechanism at q (links, joints, cut joints, the bus box) and, with a capture scene
    (contact.CaptureScene), the target and the contact forces on it."""
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    def marker(mid, mtype, ns, color, scale):
        m = Marker()
        m.header.frame_id = "world"
        m.header.stamp = stamp
        m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = scale
        m.color = ColorRGBA(r=color[0], g=color[1], b=color[2], a=1.0)
        return m
    links = marker(0, Marker.LINE_LIST, "links", (0.3, 0.65, 0.3), 0.04)
    for _, a, b, _r in drawing.link_cylinders(model, q):
        links.points += [Point(x=float(a[0]), y=float(a[1]), z=float(a[2])), Point(x=float(b[0]), y=float(b[1]), z=float(b[2]))]
    joints = marker(1, Marker.SPHERE_LIST, "joints", (0.1, 0.1, 0.1), 0.05)
    for p in drawing.joint_points(model, q).values():
        joints.points.append(Point(x=float(p[0]), y=float(p[1]), z=float(p[2])))
    cuts = marker(2, Marker.SPHERE_LIST, "cut_joints", (0.9, 0.1, 0.1), 0.07)
    for pa, _ in drawing.cut_points(model, q).values():
        cuts.points.append(Point(x=float(pa[0]), y=float(pa[1]), z=float(pa[2])))
    corners, edges = drawing.bus_box(model, q)
    bus = marker(3, Marker.LINE_LIST, BUS, (0.25, 0.4, 0.7), 0.01)
    for i, j in edges:
        for c in (corners[i], corners[j]):
            bus.points.append(Point(x=float(c[0]), y=float(c[1]), z=float(c[2])))
    out = [links, joints, cuts, bus]
    if scene is not None:
        y, cd, cm = scene.y, scene.cd, scene.cm
        target = marker(4, Marker.CYLINDER, "target", (0.8, 0.55, 0.2), 2.0 * cm.radius)
        target.scale.z = 2.0 * cm.half_length               # the cylinder's axis: its own z, as the target's
        p, o = target.pose.position, target.pose.orientation
        p.x, p.y, p.z = (float(v) for v in y[0:3])
        o.w, o.x, o.y, o.z = (float(v) for v in y[3:7])
        forces = marker(5, Marker.LINE_LIST, "contacts", (0.9, 0.1, 0.6), 0.01)
        for j in range(cd.depth.shape[0]):
            if cd.depth[j] > 0.0:
                a, b = cd.point[j], cd.point[j] + CONTACT_SCALE * cd.force[j]
                forces.points += [Point(x=float(a[0]), y=float(a[1]), z=float(a[2])),
                                  Point(x=float(b[0]), y=float(b[1]), z=float(b[2]))]
        out += [target, forces]
    return MarkerArray(markers=out)
