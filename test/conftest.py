"""Shared fixtures: every ROS test runs in a ROS domain of its own, on loopback only."""

import itertools
import os
import time

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# domains 1..100: each pytest-xdist worker has a band of its own (workers never meet), offset
# within it by the process id (so two pytest runs side by side seldom meet)
_domains = itertools.count()


def new_domain() -> int:
    """A ROS domain for one test (or one module's fixture) that no other running test uses."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:])
    band = 100 // workers
    return 1 + worker * band + (os.getpid() * 7 + next(_domains)) % band


def pytest_collection_modifyitems(items):
    """The modules that hold a ``slow`` test first, each kept whole (its module fixtures set up
    once): the longest work starts first and the workers finish together, instead of one worker
    taking the golden numbers last while the other idles (pytest-xdist hands tests out in this
    order)."""
    slow = {item.module.__name__ for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.module.__name__ not in slow)


@pytest.fixture
def domain_id():
    return new_domain()


class Bench:
    """A node under test plus a probe node, one executor, in a fresh context and domain."""

    def __init__(self, domain_id):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.probe = Node("probe", context=self.context)
        self.executor.add_node(self.probe)
        self.received: dict[str, list] = {}

    def add(self, node):
        self.executor.add_node(node)
        return node

    def listen(self, kind, topic, qos=None):
        from aerial_ftc.nodes import convert
        self.received[topic] = []
        self.probe.create_subscription(kind, topic, self.received[topic].append,
                                       qos or convert.DATA_QOS)

    def publisher(self, kind, topic, qos=None):
        from aerial_ftc.nodes import convert
        return self.probe.create_publisher(kind, topic, qos or convert.DATA_QOS)

    def spin_until(self, condition, timeout=30.0):
        """Spin until ``condition()``; ``timeout``: a guard against a hang (generous: a busy
        machine is slower, not wrong)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
            if condition():
                return True
        return False

    def answer(self, pub, msg, topic):
        """Publish ``msg`` and spin until the node under test answers it on ``topic``; returns
        that answer (the newest message there)."""
        n = len(self.received[topic])
        pub.publish(msg)
        assert self.spin_until(lambda: len(self.received[topic]) > n), f"no answer on {topic}"
        return self.received[topic][-1]

    def connected(self, pub, n=1):
        assert self.spin_until(lambda: pub.get_subscription_count() >= n), "discovery failed"

    def close(self):
        import rclpy
        for node in self.executor.get_nodes():
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def bench(domain_id):
    b = Bench(domain_id)
    yield b
    b.close()


def kept_real_time(metrics, share=0.9):
    """Whether a real-time run (`sim --mocap`, run_mocap_loop) integrated this share of its
    steps on time (``mocap.deadlines``): how it flies is only the method's where it did."""
    deadlines = metrics["mocap"]["deadlines"]
    return int(deadlines["steps_late_over_dt"]) < (1.0 - share) * int(deadlines["steps"])


def level_descent(lifts, ratio, hover=1.121 * 9.8 / 4, spread=0.1):
    """Lifts of the failsafe's level descent (core/failsafe.py) from a state near hover: their
    sum is within ratio and 2 - ratio times m g (the descent's bounded acceleration towards its
    speed), and they differ only by the small torques that bring the attitude predicted from
    the last state level."""
    return (4 * ratio * hover * (1 - 1e-9) <= sum(lifts) <= 4 * (2 - ratio) * hover * (1 + 1e-9)
            and max(lifts) - min(lifts) < spread)
