r"""The run key: a per-run secret that proves a loop message came from the run's own nodes.

Without DDS security (no SROS2 in these wheels) anyone on the domain can publish on the loop's
topics under any node name. So `dsmc_bringup` makes a key for each run (32 random bytes, a file
only its user can read) and hands it to its children outside DDS (`-p key_file:=PATH`); a
`ros2 run` deployment gives the nodes a key file of its own (``python -m dsmc_ros.runkey
PATH`` makes one). Every loop message the nodes publish then carries a message authentication
code of its content, and the nodes, the recorder and the analysis use only messages whose code
is right. No rclpy, no NumPy here: nodes, recorder and analysis share this one implementation.

The tag. HMAC-SHA256 (RFC 2104) of the message's canonical bytes, truncated to `TAG_BYTES`
(16 bytes, 128 bits), as hex. `Tagger` computes exactly ``hmac.digest(key, data, 'sha256')``
from the key's precomputed inner and outer SHA-256 states (about half the time per message).
It travels in the message: ``header.frame_id = 'dsmc1:<32 hex digits>'`` (JointState,
DiagnosticArray); std_msgs/Float64MultiArray has no header, so its first layout dimension's
label carries the stamp of the state it answers and the tag: ``'dsmc1:<sec>.<nanosec>:<tag>'``.

The canonical bytes (`message_bytes`, from an rclpy message, a rosbags message or the CDR view
of `joint_state_from_cdr`, alike):

- the purpose: ``b'dsmc1\0' + topic + b'\0' + role + b'\0'``: the topic's name as
  dsmc_ros.interface names it and the role of the publishing node ('plant', 'controller'), so
  a state can never be replayed as a command, a reference or a status;
- JointState: ``<iIIIII`` stamp sec, nanosec, and the counts of name, position, velocity,
  effort; each name as ``<I`` byte length + UTF-8; then position, velocity and effort as
  little-endian IEEE 754 doubles;
- Float64MultiArray: ``<iII`` the answered stamp and the count of data, then data as doubles;
- DiagnosticArray: ``<iII`` stamp and the count of statuses; per status ``<BI`` level and the
  count of values, then name, message, hardware_id and every key and value as ``<I`` length +
  UTF-8.

The frame_id (or the label) is not part of the bytes: it holds the tag.
"""
from .cdr import (  # noqa: F401
    CdrEffortCommand, CdrJointState, effort_command_from_cdr, joint_state_from_cdr,
    JointStateCdrReader)
from .keys import (  # noqa: F401
    generate_key, KEY_BYTES, KEY_FILE_NAME, KeyFileError, MAX_KEY_FILE_BYTES, read_key_file,
    write_key_file)
from .tags import (  # noqa: F401
    diagnostic_bytes, effort_command_bytes, effort_command_stamp, joint_state_bytes,
    message_bytes, purpose, TAG_BYTES, TAG_PREFIX, Tagger)
