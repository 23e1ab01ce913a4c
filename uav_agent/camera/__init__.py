"""uav-camera: the camera service of a real drone's companion computer (uav_agent/README.md, "uav-camera").

It answers its robot's frames query (``d3arc/<mission>/uav/<i>/frames``, ``comms.messages.WindowQuery``) as
flight-sim's camera does, with an ``OffloadBatch`` of JPEG ``Frame``s, but captured through OpenCV
(``capture.py``), stamped with the vehicle's pose from its MAVLink telemetry (``telemetry.py``) and
served from a ring buffer of recent captures on the wall clock (``service.py``). Frames carry no
ground truth: ``Frame.fire_share`` is None.
"""
