"""Test node: publishes seeded samples of every rgbd_msgs message and serves every service.

Topics `/samples/<Message>` (reliable, transient local, one message per seed),
`/camera/rgbd` (one full-size frame, seed 0), services `/samples/<Service>`
that answer the seed-0 response sample only to the seed-0 request sample
(anything else gets an empty response). Runs until SIGINT; exit code 0.
Usage: sample_publisher.py SEEDS
"""

import sys

import rclpy
from message_samples import camera_frame, interface_types, message_class, sample, to_rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from rgbd_camera.conversions import RclpyBackend, rgbd_to_msg


def latched(depth):
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


class SamplePublisher(Node):
    def __init__(self, seeds):
        super().__init__("sample_publisher")
        self.publishers_by_type = {}
        for type_name in interface_types("msg"):
            name = type_name.rsplit("/", 1)[1]
            publisher = self.create_publisher(
                message_class(type_name), f"/samples/{name}", latched(seeds)
            )
            for seed in range(seeds):
                publisher.publish(to_rclpy(sample(type_name, seed)))
            self.publishers_by_type[type_name] = publisher
        frame_publisher = self.create_publisher(
            message_class("rgbd_msgs/msg/RGBD"), "/camera/rgbd", latched(1)
        )
        frame_publisher.publish(rgbd_to_msg(camera_frame(0), RclpyBackend()))
        self.frame_publisher = frame_publisher
        self.sample_services = [self.serve(type_name) for type_name in interface_types("srv")]
        self.get_logger().info("ready")

    def serve(self, type_name):
        service_class = message_class(type_name)
        expected_request = to_rclpy(sample(f"{type_name}_Request", 0))
        answer = to_rclpy(sample(f"{type_name}_Response", 0))

        def callback(request, response):
            return answer if request == expected_request else response

        name = type_name.rsplit("/", 1)[1]
        return self.create_service(service_class, f"/samples/{name}", callback)


def main():
    rclpy.init()
    node = SamplePublisher(int(sys.argv[1]))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
