"""The serialized-message codecs of the nodes against rclpy's own serializer, both ways."""

import random

import pytest
from geometry_msgs.msg import AccelStamped, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from aerial_ftc.nodes import cdr, convert

FRAMES = ["", "a", "ab", "abc", "world", "base_link", "mocap/rigid_body_12"]   # every alignment


def numbers(rng, n):
    return [rng.uniform(-1e3, 1e3) for _ in range(n)]


@pytest.mark.parametrize("frame", FRAMES)
def test_encoded_messages_deserialize_to_the_values_with_rclpy(frame):
    rng = random.Random(1)
    sec, ns = 12, 345_678_901
    odom = deserialize_message(
        cdr.Encoder(Odometry, frame, frame[::-1]).encode(sec, ns, v := numbers(rng, 13)), Odometry)
    assert (odom.header.frame_id, odom.child_frame_id) == (frame, frame[::-1])
    assert (odom.header.stamp.sec, odom.header.stamp.nanosec) == (sec, ns)
    p, o, tw = odom.pose.pose.position, odom.pose.pose.orientation, odom.twist.twist
    assert [p.x, p.y, p.z, o.x, o.y, o.z, o.w] == v[:7]
    assert [tw.linear.x, tw.linear.y, tw.linear.z,
            tw.angular.x, tw.angular.y, tw.angular.z] == v[7:]
    assert not odom.pose.covariance.any() and not odom.twist.covariance.any()

    joints = deserialize_message(
        cdr.Encoder(JointState, frame).encode(sec, ns, v := numbers(rng, 4)), JointState)
    assert joints.header.frame_id == frame and list(joints.effort) == v
    assert joints.name == convert.ROTORS and len(joints.position) == len(joints.velocity) == 0

    vec = deserialize_message(
        cdr.Encoder(Vector3Stamped, frame).encode(sec, ns, v := numbers(rng, 3)), Vector3Stamped)
    assert vec.header.frame_id == frame and convert.values_of(vec) == v
    for kind in (AccelStamped, TwistStamped):
        six = deserialize_message(cdr.Encoder(kind, frame).encode(sec, ns, v := numbers(rng, 6)),
                                  kind)
        assert six.header.frame_id == frame and convert.values_of(six) == v
    clock = deserialize_message(cdr.Encoder(Clock).encode(sec, ns, ()), Clock)
    assert (clock.clock.sec, clock.clock.nanosec) == (sec, ns)


@pytest.mark.parametrize("frame", FRAMES)
def test_decoders_read_what_rclpy_serialized(frame):
    rng = random.Random(2)
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 7, 999
    msg.header.frame_id, msg.child_frame_id = frame, frame + "x"
    p, o, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    v = numbers(rng, 13)
    p.x, p.y, p.z, o.x, o.y, o.z, o.w = v[:7]
    tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z = v[7:]
    msg.pose.covariance = numbers(rng, 36)
    assert cdr.odometry(serialize_message(msg)) == ((7, 999), tuple(v[:7]), tuple(v[7:]))

    vec = Vector3Stamped()
    vec.header.frame_id = frame
    vec.vector.x, vec.vector.y, vec.vector.z = v[:3]
    assert cdr.vector(serialize_message(vec)) == ((0, 0), tuple(v[:3]))
    acc = AccelStamped()
    acc.header.frame_id = frame
    acc.accel.linear.x, acc.accel.angular.z = 1.5, -2.5
    assert cdr.vector(serialize_message(acc), 6) == ((0, 0), (1.5, 0.0, 0.0, 0.0, 0.0, -2.5))
    assert cdr.clock(serialize_message(Clock(clock=convert.stamp(3.25)))) == (3, 250_000_000)


def test_joint_states_of_any_layout_give_their_efforts():
    """Names, positions and velocities of any length; the cached layout is only reused for
    the same bytes before effort."""
    rng = random.Random(3)
    for names, n_pos, n_vel, n_eff in [(convert.ROTORS, 0, 0, 4), (["a"], 1, 0, 4),
                                       (["abcde", "b"], 0, 3, 2), ([], 0, 0, 0),
                                       (convert.ROTORS, 0, 0, 4), (["x" * 9] * 4, 4, 4, 4)]:
        msg = JointState(name=names, position=numbers(rng, n_pos), velocity=numbers(rng, n_vel),
                         effort=numbers(rng, n_eff))
        msg.header.frame_id = "base_link"
        assert cdr.efforts(serialize_message(msg)) == ((0, 0), tuple(msg.effort))
        for _ in range(2):          # again, through the cached layout
            msg.effort = numbers(rng, n_eff)
            assert cdr.efforts(serialize_message(msg)) == ((0, 0), tuple(msg.effort))


@pytest.mark.parametrize("decode", [cdr.odometry, cdr.efforts, cdr.vector, cdr.clock])
def test_truncated_or_garbage_bytes_are_malformed_not_a_crash(decode):
    good = {cdr.odometry: serialize_message(Odometry()),
            cdr.efforts: serialize_message(JointState()),
            cdr.vector: serialize_message(Vector3Stamped()),
            cdr.clock: serialize_message(Clock())}[decode]
    for data in (good[:6], cdr.LITTLE + b"\xff\xff\xff\x7f" * 4):
        with pytest.raises(cdr.Malformed):
            decode(data)


def test_a_paper_state_survives_odometry_both_ways():
    y = [0.1, -0.2, 0.5, 0.05, -0.04, 1.2, 0.3, -0.1, 0.02, 0.4, -0.3, 0.2]
    _, pose, twist = cdr.odometry(cdr.Encoder(Odometry, "world").encode(0, 0,
                                                                         convert.pose_twist(y)))
    assert convert.state_from(pose, twist) == pytest.approx(y, abs=1e-12)
