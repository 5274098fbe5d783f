"""The cell drawn live: meshes (volume, poles, convergence), colours, CDR bytes, the ROS topic."""

import math
import statistics
import threading
import time

import numpy as np
import pytest

from cell_injection import drawing


def mesh_volume(verts):
    """Enclosed volume of a triangle list by the divergence theorem (positive if wound outward)."""
    v = np.asarray(verts).reshape(-1, 3, 3)
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def test_a_revolved_sphere_is_closed_wound_outward_and_converges_at_second_order():
    errors = []
    for n in (24, 48):
        rho, eta, s = drawing.sphere_meridian(n)
        verts, vals = drawing.revolve(rho, eta, s, n)
        assert verts.shape == (6 * (n - 1) * n, 3) and vals.shape == (verts.shape[0],)
        errors.append(abs(mesh_volume(verts) / (4 * math.pi / 3) - 1))
    assert errors[0] < 0.02
    assert 3.0 < errors[0] / errors[1] < 5.0               # halving h quarters the error


def test_colours_run_from_blue_to_red_on_a_fixed_scale():
    c = drawing.stress_colours([0.0, 0.5, 1.0, 7.0], 1.0, alpha=0.5)
    assert c.dtype == np.dtype("<f4") and c.shape == (4, 4)
    assert c[0, 2] > c[0, 0] and c[2, 0] > c[2, 2]          # blue at 0, red at the scale
    np.testing.assert_array_equal(c[3], c[2])               # clipped above the scale
    assert np.all(c[:, 3] == 0.5)


@pytest.fixture(scope="module")
def zebrafish_shapes():
    from cell_injection.mechanics import CellModel
    from cell_injection.mechanics.formulations import backend

    model = CellModel.preset("zebrafish")
    grid = np.array([0.05, 0.1, 0.2, 0.3, 0.45])
    sols = backend(model.formulation, model.geometry.tip_ratio, model.law).curve(grid)
    return grid, drawing.ShapeTable(grid, sols, points=48)


def test_drawn_states_keep_the_cells_volume_and_touch_needle_and_substrate(zebrafish_shapes):
    grid, table = zebrafish_shapes
    assert list(table.delta) == list(grid)
    for i, d in enumerate(grid):
        rho, eta, stress = table.at(d)
        np.testing.assert_array_equal(rho, table.rho[i])    # a grid point is that state
        assert rho[0] == rho[-1] == 0.0                     # closed at both poles
        assert eta[0] == pytest.approx(0.0, abs=1e-12)      # on the substrate
        assert eta[-1] == pytest.approx(2.0 - d, abs=1e-9)  # under the needle face
        assert stress.min() > -1e-4 * stress.max()         # slack regions: no stress
        verts, _ = drawing.revolve(rho, eta, stress, 72)
        # incompressible contents: the drawn cell holds the undeformed sphere's volume
        assert mesh_volume(verts) == pytest.approx(4 * math.pi / 3, rel=0.01), d
    # between two states: the average of their meridians, the stress growing with depth
    mid = table.at(0.25)
    np.testing.assert_allclose(mid[0], 0.5 * (table.rho[2] + table.rho[3]))
    assert table.stress[0].max() < table.stress[-1].max()
    assert table.at(0.01) is None and table.at(5.0)[1][-1] == table.eta[-1][-1]


def test_marker_bytes_are_what_rclpy_serialises():
    pytest.importorskip("rclpy")
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    rho, eta, s = drawing.sphere_meridian(12)
    verts, vals = drawing.revolve(rho, eta, s + eta, 10)
    cols = drawing.stress_colours(vals, 2.0)
    data = drawing.marker_array_cdr([
        drawing.Marker("cell", 0, drawing.TRIANGLE_LIST, "stage", points=verts, colors=cols),
        drawing.Marker("n", 7, drawing.CYLINDER, "needle_frame", position=(1.0, -2.0, 3.5),
                       scale=(0.1, 0.2, 0.3), color=(0.1, 0.2, 0.3, 0.4), text="tip")],
        1_700_000_000_123_456_789)
    msg = deserialize_message(data, MarkerArray)
    # rclpy's own CDR of the same message has the same layout (its padding bytes are left
    # uninitialised by Fast CDR, so equal length and equal content, not equal bytes)
    again = serialize_message(msg)
    assert len(again) == len(data) and deserialize_message(again, MarkerArray) == msg
    cell, needle = msg.markers
    assert (cell.header.stamp.sec, cell.header.stamp.nanosec) == (1_700_000_000, 123_456_789)
    assert cell.type == Marker.TRIANGLE_LIST and cell.header.frame_id == "stage"
    got = np.array([(p.x, p.y, p.z) for p in cell.points])
    np.testing.assert_array_equal(got, verts)
    np.testing.assert_array_equal(np.array([(c.r, c.g, c.b, c.a) for c in cell.colors],
                                           dtype="<f4"), cols)
    assert needle.id == 7 and needle.type == Marker.CYLINDER and needle.text == "tip"
    assert (needle.pose.position.y, needle.scale.z, needle.pose.orientation.w) == (-2.0, 0.3, 1.0)


def test_tip_speed_and_acceleration_from_the_transforms():
    """
    A quadratic fit over the last 0.25 s of stage -> needle transforms (50 Hz, 0.25 um
    encoder steps) recovers the pierce speed and acceleration that C1 needs.
    """
    from collections import deque
    from types import SimpleNamespace

    pytest.importorskip("rclpy")
    from cell_injection.nodes.cell_drawing import CellDrawing

    v0, a0 = 1e-3, 4e-3                     # 1 mm/s, accelerating at 4 mm/s^2 into the cell
    t = np.arange(0.0, 1.0, 0.02)
    z = np.round((-v0 * t - 0.5 * a0 * t ** 2) / 0.25e-6) * 0.25e-6
    fake = SimpleNamespace(_tip=deque(zip(t, 0 * t, 0 * t + 2e-3, z), maxlen=64))
    x, y, tip_z, v, a = CellDrawing.needle_motion(fake)
    assert (x, y, tip_z) == (0.0, 2e-3, z[-1])
    assert v == pytest.approx(v0 + a0 * t[-1], rel=0.01)
    assert a == pytest.approx(a0, rel=0.1)
    assert CellDrawing.needle_motion(SimpleNamespace(_tip=deque())) is None


# --- the ROS topic ---------------------------------------------------------------------------

def test_markers_only_while_someone_subscribes(ros_context, spin):
    pytest.importorskip("rclpy")
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray

    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    from cell_injection.nodes.model_node import ModelNode
    from fake_cell_model import fake_model_factory
    from rosutil import wait_future, wait_until

    node = spin(ModelNode(model_factory=fake_model_factory, context=ros_context))
    peer = spin(Node("viewer", context=ros_context))
    time.sleep(0.5)                      # several frame periods with nobody watching
    assert node.drawing.frames == 0
    assert peer.count_subscribers("/tf") == 0               # no input stream either

    got, lock = [], threading.Lock()

    def on_markers(msg):
        with lock:
            got.append(msg)

    # raw, decoded after: 7560 Points as Python objects would cost this viewer ~100 ms a frame
    sub = peer.create_subscription(MarkerArray, "cell_markers", on_markers, 5, raw=True)
    tf_pub = peer.create_publisher(TFMessage, "/tf", 10)
    assert wait_until(lambda: peer.count_subscribers("/tf") == 1, 10.0)
    tf = TransformStamped()
    tf.header.frame_id, tf.child_frame_id = "stage", "needle"
    tf.transform.translation.z = -100e-6                    # 100 um into the cell at z = 0
    for _ in range(5):
        tf.header.stamp = peer.get_clock().now().to_msg()
        tf_pub.publish(TFMessage(transforms=[tf]))
        time.sleep(0.02)
    assert wait_until(lambda: len(got) >= 12, 20.0), len(got)
    with lock:
        frames = [deserialize_message(m, MarkerArray) for m in got]
    # the node's clock stamps each frame: at least 10 a second
    stamps = [m.markers[0].header.stamp.sec + 1e-9 * m.markers[0].header.stamp.nanosec
              for m in frames]
    assert statistics.median(np.diff(stamps)) <= 0.1, np.diff(stamps)
    cell, tip, substrate = frames[-1].markers
    assert cell.header.frame_id == "stage" and len(cell.points) == len(cell.colors) > 1000
    assert tip.pose.position.z == pytest.approx(-100e-6 + 0.5 * tip.scale.z, abs=1e-12)
    assert min(p.z for p in cell.points) == pytest.approx(-1e-3, abs=1e-9)   # on the substrate

    # destroyed in the executor's thread (from another one it can vanish from under the wait)
    wait_future(peer.executor.create_task(lambda: peer.destroy_subscription(sub)), 5.0)
    assert wait_until(lambda: peer.count_subscribers("/tf") == 0, 5.0)
    n = node.drawing.frames
    time.sleep(0.5)
    assert node.drawing.frames == n                         # nobody watches: nothing drawn


def fields_of(text):
    """{field name: type} of a .msg text (constants and comments left out)."""
    out = {}
    for line in text.splitlines():
        words = line.split("#", 1)[0].split()
        if len(words) >= 2 and "=" not in words[1] and "=" not in words[0]:
            out[words[1]] = words[0]
    return out


def test_the_foxglove_layout_names_topics_and_fields_that_exist():
    """
    Every message path of docs/foxglove_layout.json is a topic of cell_injection.topics and
    a field of its type (a renamed topic or field would break the layout silently).
    """
    import json
    from pathlib import Path

    from cell_injection import topics
    from cell_injection.recording.schemas import definition_text, field_types

    layout = json.loads((Path(__file__).resolve().parents[1] / "docs" /
                         "foxglove_layout.json").read_text())
    known = {t.log_name: t.type_name for t in vars(topics).values()
             if isinstance(t, topics.Topic)}
    configs = layout["configById"].values()
    paths = [p["value"] for cfg in configs for p in cfg.get("paths", [])]
    paths += [t for cfg in configs for t in cfg.get("topics", {})]
    paths += [cfg["topicToRender"] for cfg in configs if "topicToRender" in cfg]
    assert len(paths) >= 7
    for path in paths:
        topic, _, rest = path.partition(".")
        assert topic in known, path
        pkg, name = known[topic].split("/msg/")
        for part in filter(None, rest.split(".")):
            fields = fields_of(definition_text(f"{pkg}/{name}"))
            assert part in fields, (path, part, sorted(fields))
            nested = list(field_types(f"{fields[part]} {part}\n", pkg))
            if nested:
                pkg, name = nested[0]
