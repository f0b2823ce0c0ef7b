"""trussbot_ros.conversions: PointCloud2 and MarkerArray builders, with rclpy message classes and
with rosbags typestore classes (the same content either way)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trussbot_core.config import load_scenario
from trussbot_ros import conversions as conv


@pytest.fixture(scope="module")
def gripper():
    from trussbot_core.integrator import Simulator

    sc = load_scenario("gripper")
    sim = Simulator(sc)
    sim.set_tendon_lengths({"close": 0.03})
    for _ in range(5):
        sim.step()
    return sc, sim


@pytest.fixture(params=["rclpy", "rosbags"])
def factory(request):
    if request.param == "rclpy":
        return conv.RclpyMessages()
    from trussbot_ros.offline_bag import typestore

    return conv.RosbagsMessages(typestore())


def test_pointcloud2_layout_and_roundtrip(factory, gripper) -> None:
    _, sim = gripper
    msg = conv.pointcloud2(factory, sim.q, 1_500_000_123)
    assert msg.header.frame_id == "world"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 500_000_123)
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, len(sim.q), 12, 12 * len(sim.q))
    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
        ("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1)]
    assert msg.is_bigendian is False and msg.is_dense is True
    assert len(msg.data) == 12 * len(sim.q)
    np.testing.assert_allclose(conv.pointcloud2_xyz(msg), sim.q, atol=1e-6)


@pytest.mark.parametrize(("bigendian", "dtype", "datatype"), [(True, ">f4", 7), (True, ">f8", 8), (False, "<f8", 8)])
def test_pointcloud2_xyz_reads_other_layouts(factory, bigendian: bool, dtype: str, datatype: int) -> None:
    """A cloud from elsewhere: big-endian or float64, an extra field before x, padding."""
    rng = np.random.default_rng(3)
    q = rng.standard_normal((7, 3))
    size = np.dtype(dtype).itemsize
    point = np.zeros(7, dtype=[("i", dtype), ("x", dtype), ("y", dtype), ("z", dtype), ("pad", "u1", (4,))])
    point["x"], point["y"], point["z"], point["i"] = q[:, 0], q[:, 1], q[:, 2], 99.0
    fields = [factory.new("sensor_msgs/msg/PointField", name=n, offset=k * size, datatype=datatype, count=1)
              for k, n in enumerate(["intensity", "x", "y", "z"])]
    msg = factory.new("sensor_msgs/msg/PointCloud2", header=conv.header(factory, 0), height=1, width=7, fields=fields,
                      is_bigendian=bigendian, point_step=point.itemsize, row_step=7 * point.itemsize,
                      data=factory.uint8_array(point.tobytes()), is_dense=True)
    np.testing.assert_allclose(conv.pointcloud2_xyz(msg), q, rtol=1e-6 if size == 4 else 0)
    with pytest.raises(ValueError, match="no field"):
        conv.pointcloud2_xyz(factory.new("sensor_msgs/msg/PointCloud2", fields=fields[:2]))


def test_pointcloud2_not_dense_with_nan(factory) -> None:
    q = np.zeros((4, 3))
    q[2, 1] = np.nan
    assert conv.pointcloud2(factory, q, 0).is_dense is False


def _check_markers(array, sc, sim) -> None:
    markers = array.markers
    assert [(m.ns, m.id) for m in markers] == [("edges", 0), ("faces", 0), ("tendons", 0)]
    for m in markers:
        assert m.header.frame_id == "world"
        o = m.pose.orientation
        assert math.isclose(o.x ** 2 + o.y ** 2 + o.z ** 2 + o.w ** 2, 1.0)
        assert m.scale.x > 0 and m.scale.y > 0 and m.scale.z > 0
        assert 0.0 < m.color.a <= 1.0
        assert m.action == conv.ADD
        assert m.lifetime.sec == 0 and m.lifetime.nanosec == 0
    edges, faces, tendons = markers
    assert edges.type == conv.LINE_LIST and len(edges.points) == 2 * len(sc.truss.edges())
    assert faces.type == conv.TRIANGLE_LIST and len(faces.points) == 12 * sc.truss.n_modules
    assert tendons.type == conv.LINE_LIST and len(tendons.points) == 2 * len(sc.truss.tendons)
    assert len(tendons.colors) == len(tendons.points)
    e0 = sc.truss.edges()[0]
    p = edges.points[1]
    np.testing.assert_allclose([p.x, p.y, p.z], sim.q[e0[1]])


def test_marker_array_is_valid_for_rviz(factory, gripper) -> None:
    sc, sim = gripper
    array = conv.marker_array(factory, sim.q, sc.truss.edges(), sc.truss.tendon_pairs(),
                              sim.tendon_tensions(), 7)
    _check_markers(array, sc, sim)


def test_faces_are_wound_outwards(gripper) -> None:
    _, sim = gripper
    tri = conv.face_triangles(sim.q).reshape(-1, 4, 3, 3)     # (N, faces, corners, xyz)
    centre = sim.q.reshape(-1, 4, 3).mean(axis=1)
    normal = np.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])
    outward = np.einsum("nfk,nfk->nf", normal, tri[:, :, 0] - centre[:, None])
    assert np.all(outward > 0)


def test_tension_colours() -> None:
    rgba = conv.tension_colours(np.array([0.0, -1.0, np.nan, 1.0, 2.0, 10.0]), tension_scale=2.0)
    assert rgba.shape == (6, 4)
    for k in range(3):
        assert tuple(rgba[k]) == conv.SLACK_COLOUR
    np.testing.assert_allclose(rgba[3, :3], [1.0, 1.0, 0.1])   # half scale: yellow
    np.testing.assert_allclose(rgba[4, :3], [1.0, 0.0, 0.1])   # full scale: red
    np.testing.assert_allclose(rgba[5], rgba[4])                # saturates
    assert np.all((rgba >= 0) & (rgba <= 1))


def test_no_tendons_gives_a_delete_with_the_same_id(factory) -> None:
    sc = load_scenario("chain")
    array = conv.marker_array(factory, sc.q0, sc.truss.edges(), np.zeros((0, 2), int), np.zeros(0), 0)
    tendons = array.markers[2]
    assert (tendons.ns, tendons.id, tendons.action) == ("tendons", 0, conv.DELETE)


def test_tendon_state_and_command(factory) -> None:
    state = conv.tendon_state(factory, ["a", "b"], np.array([0.1, 0.2]), np.array([0.09, 0.2]),
                              np.array([0.0, 1.5]), 2_000_000_000)
    assert list(state.names) == ["a", "b"]
    np.testing.assert_allclose(state.tensions, [0.0, 1.5])
    assert state.header.stamp.sec == 2
    cmd = conv.tendon_command(factory, ["a"], [0.05], 0)
    assert list(cmd.names) == ["a"] and list(cmd.lengths) == [0.05]


def test_both_backends_serialise_to_the_same_messages(gripper) -> None:
    """rclpy-built markers, deserialised by rosbags, equal the rosbags-built ones."""
    from rclpy.serialization import serialize_message

    from trussbot_ros.offline_bag import typestore

    sc, sim = gripper
    store = typestore()
    args = (sim.q, sc.truss.edges(), sc.truss.tendon_pairs(), sim.tendon_tensions(), 42)
    from_rclpy = store.deserialize_cdr(serialize_message(conv.marker_array(conv.RclpyMessages(), *args)),
                                       "visualization_msgs/msg/MarkerArray")
    from_rosbags = conv.marker_array(conv.RosbagsMessages(store), *args)
    for a, b in zip(from_rclpy.markers, from_rosbags.markers, strict=True):
        assert (a.ns, a.id, a.type, a.action) == (b.ns, b.id, b.type, b.action)
        np.testing.assert_allclose([[p.x, p.y, p.z] for p in a.points], [[p.x, p.y, p.z] for p in b.points])
        np.testing.assert_allclose([[c.r, c.g, c.b, c.a] for c in a.colors],
                                   [[c.r, c.g, c.b, c.a] for c in b.colors], rtol=1e-6)
    cloud = store.deserialize_cdr(serialize_message(conv.pointcloud2(conv.RclpyMessages(), sim.q, 42)),
                                  "sensor_msgs/msg/PointCloud2")
    np.testing.assert_allclose(conv.pointcloud2_xyz(cloud), sim.q, atol=1e-6)


@pytest.mark.parametrize("case", ["gripper", "no tendons"])
def test_marker_array_cdr_is_the_message_rosbags_serialises(gripper, case) -> None:
    """The arrays written straight to CDR are, byte for byte, rosbags' own serialisation of the
    message built from objects (an independent CDR writer: alignment, zero padding, every field
    of Jazzy's Marker), for an array with per-point colours and for one with a DELETE."""
    from trussbot_ros.offline_bag import typestore

    sc, sim = gripper
    pairs, tensions = (sc.truss.tendon_pairs(), sim.tendon_tensions()) if case == "gripper" else (np.zeros((0, 2), int), np.zeros(0))
    args = (sim.q, sc.truss.edges(), pairs, tensions, 3_000_000_007)
    kwargs = {"frame_id": "odom", "line_width": 0.003, "tension_scale": 0.5}
    store = typestore()
    expected = bytes(store.serialize_cdr(conv.marker_array(conv.RosbagsMessages(store), *args, **kwargs),
                                         "visualization_msgs/msg/MarkerArray"))
    assert conv.marker_array_cdr(*args, **kwargs) == expected


def test_marker_array_cdr_deserialises_in_rclpy_to_the_built_message(gripper) -> None:
    """rclpy reads the bytes back into the MarkerArray it builds from objects and serialises
    itself (both read back, so that the colours are float32 on either side)."""
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    sc, sim = gripper
    args = (sim.q, sc.truss.edges(), sc.truss.tendon_pairs(), sim.tendon_tensions(), 42)
    built = deserialize_message(serialize_message(conv.marker_array(conv.RclpyMessages(), *args)), MarkerArray)
    assert deserialize_message(conv.marker_array_cdr(*args), MarkerArray) == built
