<?xml version="1.0"?>
<!--
  rat_hil MAVLink 2 dialect: the link between the rat-hil host runtime and the rat robot
  firmware (docs/protocol.md is the specification; this file is the single source of truth
  for the wire format).  C headers and the Python module are generated from this file by
  pymavlink's mavgen; neither side has a hand-written codec.  The host link's message classes
  (rat_hil/link/messages.py) are generated from it too (rat_hil/protocol/gen_messages.py): a
  field's default attribute (the MAVLink schema's) is its default there, and a field after
  <extensions/> defaults to zero.  The CAN DBC is laid out from it by firmware/tools/gen_dbc.py.

  Message ids live in the private block 44000..44099, which no dialect shipped with
  pymavlink uses (tests/test_protocol.py checks this).  The dialect includes the standard
  minimal set (minimal.xml beside this file, an unmodified copy of MAVLink's: HEARTBEAT, id
  0), which the firmware sends beside RAT_HEARTBEAT so that generic MAVLink tools see it; the
  wire format depends on these two files alone.

  Conventions: host = the rat-hil runtime (system id 255), firmware = the robot MCU or the
  SITL (system id 1, component id 1).  Foot order FL, FR, RL, RR; bit k of a contact mask is
  foot k.  Servo order fl_hip, fl_reel, fr_hip, fr_reel, rl_hip, rl_reel, rr_hip, rr_reel.
  Quaternions are (w, x, y, z).
-->
<mavlink>
  <include>minimal.xml</include>
  <version>1</version>
  <dialect>0</dialect>
  <enums>
    <enum name="RAT_PROTOCOL">
      <description>Protocol constants.</description>
      <entry value="1" name="RAT_PROTOCOL_VERSION">
        <description>Version of this protocol. Bumped on any incompatible change of messages or semantics; the firmware refuses to arm until a RAT_HELLO with this version was received.</description>
      </entry>
      <entry value="2" name="RAT_WATCHDOG_TICKS_MIN">
        <description>Shortest watchdog the firmware accepts (ticks); RAT_CONFIG_SET outside RAT_WATCHDOG_TICKS_MIN..RAT_WATCHDOG_TICKS_MAX is INVALID (0 = off only in a debug build).</description>
      </entry>
      <entry value="30" name="RAT_WATCHDOG_TICKS_MAX">
        <description>Longest watchdog the firmware accepts (ticks).</description>
      </entry>
      <entry value="200" name="RAT_MAX_DELTA_PER_TICK_MILLI">
        <description>The firmware's own change limit of host actions, in thousandths of the normalised range per tick: |a - previous| &lt;= 0.2 * n_step per cluster and servo (RAT_FLAG_RATE_LIMITED).</description>
      </entry>
      <entry value="15" name="RAT_WATCHDOG_TICKS_DEFAULT">
        <description>Watchdog of a new session (ticks, 250 ms at 60 Hz) until its RAT_CONFIG_SET; nothing of a previous session survives.</description>
      </entry>
    </enum>
    <enum name="RAT_NODE">
      <description>Sender of a RAT_HEARTBEAT.</description>
      <entry value="1" name="RAT_NODE_HOST"><description>The host runtime.</description></entry>
      <entry value="2" name="RAT_NODE_FIRMWARE"><description>The firmware (MCU or SITL).</description></entry>
    </enum>
    <enum name="RAT_STATE">
      <description>Firmware state machine.</description>
      <entry value="0" name="RAT_STATE_DISARMED"><description>Servo outputs off (no pulses, servos limp). Configuration and calibration may be changed.</description></entry>
      <entry value="1" name="RAT_STATE_ARMED"><description>Servos at their neutral (centre) pulse, waiting for the first action.</description></entry>
      <entry value="2" name="RAT_STATE_RUNNING"><description>Executing actions cluster by cluster.</description></entry>
      <entry value="3" name="RAT_STATE_FAULT"><description>Servo outputs off after an internal fault; needs RAT_CMD_CLEAR_FAULT.</description></entry>
    </enum>
    <enum name="RAT_OBS_MODE">
      <description>How a cluster state is formed from the ticks of its cluster.</description>
      <entry value="0" name="RAT_OBS_MODE_MEAN"><description>Incremental mean of vel, gyro, quat and OR of contacts over the cluster (paper eq. 5).</description></entry>
      <entry value="1" name="RAT_OBS_MODE_LAST"><description>Values and contacts of the last tick of the cluster.</description></entry>
      <entry value="2" name="RAT_OBS_MODE_ESTIMATED"><description>Incremental mean and contact OR as MEAN, of the on-board estimator's vel, bias-corrected gyro and heading-relative quat instead of the sample's vel, gyro and quat (RAT_CAP_ESTIMATOR).</description></entry>
    </enum>
    <enum name="RAT_FOOT" bitmask="true">
      <description>Foot contact bits.</description>
      <entry value="1" name="RAT_FOOT_FL"><description>Front left.</description></entry>
      <entry value="2" name="RAT_FOOT_FR"><description>Front right.</description></entry>
      <entry value="4" name="RAT_FOOT_RL"><description>Rear left.</description></entry>
      <entry value="8" name="RAT_FOOT_RR"><description>Rear right.</description></entry>
    </enum>
    <enum name="RAT_FLAG" bitmask="true">
      <description>Status flags of a cluster, a tick or the firmware.</description>
      <entry value="1" name="RAT_FLAG_LATE"><description>The next action was late: the cluster held (re-executed) the previous action.</description></entry>
      <entry value="2" name="RAT_FLAG_WATCHDOG"><description>The link watchdog tripped (latched until the next arm).</description></entry>
      <entry value="4" name="RAT_FLAG_FAULT"><description>The firmware is in RAT_STATE_FAULT.</description></entry>
      <entry value="8" name="RAT_FLAG_ACTION_REJECTED"><description>The action contained a non-finite value and was rejected; the last valid action was held.</description></entry>
      <entry value="16" name="RAT_FLAG_ACTION_CLAMPED"><description>An action component was outside [-1, 1] and was clamped.</description></entry>
      <entry value="32" name="RAT_FLAG_SERVO_LIMITED"><description>A servo angle or pulse was limited by its calibration limits.</description></entry>
      <entry value="64" name="RAT_FLAG_LOCKSTEP"><description>Lockstep mode is on.</description></entry>
      <entry value="128" name="RAT_FLAG_SENSOR_INVALID"><description>A sensor sample contained a non-finite value (replaced by the previous sample).</description></entry>
      <entry value="256" name="RAT_FLAG_SEQ_GAP"><description>Host frames were skipped or repeated (sequence numbers) since the previous cluster state.</description></entry>
      <entry value="512" name="RAT_FLAG_ACTION_OVERWRITTEN"><description>More than one action arrived for one cluster boundary; the newest was used.</description></entry>
      <entry value="1024" name="RAT_FLAG_TX_OVERFLOW"><description>Outgoing frames were dropped because the TX buffer was full.</description></entry>
      <entry value="2048" name="RAT_FLAG_HANDSHAKE"><description>A RAT_HELLO with a matching protocol version was received.</description></entry>
      <entry value="4096" name="RAT_FLAG_AUTONOMOUS"><description>Autonomous mode: the on-board policy chooses the actions; the host supervises.</description></entry>
      <entry value="8192" name="RAT_FLAG_ACTION_REPEATED"><description>A repeated RAT_ACTION (the cluster id of the last or the pending action, or a repeated sequence number) was dropped.</description></entry>
      <entry value="16384" name="RAT_FLAG_PAIRED"><description>The firmware has a signing key: it accepts only frames signed with it (MAVLink 2 signing) for anything that could move the robot or change its configuration.</description></entry>
      <entry value="32768" name="RAT_FLAG_RATE_LIMITED"><description>The firmware's own per-cluster change limit limited the action of this cluster.</description></entry>
    </enum>
    <enum name="RAT_FAULT">
      <description>Fault codes.</description>
      <entry value="0" name="RAT_FAULT_NONE"><description>No fault.</description></entry>
      <entry value="1" name="RAT_FAULT_SENSOR"><description>Too many consecutive invalid sensor samples.</description></entry>
      <entry value="2" name="RAT_FAULT_CONFIG"><description>Invalid configuration or calibration.</description></entry>
      <entry value="3" name="RAT_FAULT_HOST"><description>Fault requested by the host (RAT_CMD_FAULT).</description></entry>
    </enum>
    <enum name="RAT_CMD">
      <description>Commands of RAT_COMMAND.</description>
      <entry value="1" name="RAT_CMD_ARM"><description>DISARMED -> ARMED (servos to neutral). Needs a prior handshake and a valid configuration.</description></entry>
      <entry value="2" name="RAT_CMD_DISARM"><description>Any state except FAULT -> DISARMED (servos off).</description></entry>
      <entry value="3" name="RAT_CMD_CLEAR_FAULT"><description>FAULT -> DISARMED.</description></entry>
      <entry value="4" name="RAT_CMD_FAULT"><description>Any state -> FAULT (emergency stop from the host).</description></entry>
      <entry value="5" name="RAT_CMD_GET_CONFIG"><description>Firmware answers RAT_CONFIG.</description></entry>
      <entry value="6" name="RAT_CMD_GET_STATUS"><description>Firmware answers RAT_STATUS.</description></entry>
      <entry value="7" name="RAT_CMD_RESET_COUNTERS"><description>Zero the link and timing counters of RAT_STATUS.</description></entry>
      <entry value="9" name="RAT_CMD_AUTO_ENTER"><description>ARMED or RUNNING, free running, firmware built with a policy whose N_step, observation mode and tick rate equal the configuration: from the next cluster boundary the on-board policy chooses the actions (a neutral reset cluster first). INVALID on a mismatch (RAT_STATUSTEXT says which), UNSUPPORTED without a policy.</description></entry>
      <entry value="10" name="RAT_CMD_AUTO_LEAVE"><description>Leave autonomous mode: the pending on-board action is dropped and the host's actions count again.</description></entry>
      <entry value="11" name="RAT_CMD_RESEND_STATE"><description>Send the last RAT_CLUSTER_STATE again (a host that lost it asks instead of waiting for its timeout). Read-only.</description></entry>
      <entry value="12" name="RAT_CMD_SETUP_SIGNING"><description>Not sent as a RAT_COMMAND: the command value of the RAT_COMMAND_ACK that answers RAT_SETUP_SIGNING.</description></entry>
      <entry value="8" name="RAT_CMD_SITL_RESET"><description>SITL only (RAT_CAP_SITL): the next arm starts the twin's episode from the start pose drawn with seed = param. DISARMED only; UNSUPPORTED on a robot.</description></entry>
    </enum>
    <enum name="RAT_RESULT">
      <description>Result of a command or set request.</description>
      <entry value="0" name="RAT_RESULT_ACCEPTED"><description>Done.</description></entry>
      <entry value="1" name="RAT_RESULT_DENIED"><description>Not allowed in the current state (see the state field).</description></entry>
      <entry value="2" name="RAT_RESULT_INVALID"><description>Invalid parameter.</description></entry>
      <entry value="3" name="RAT_RESULT_UNSUPPORTED"><description>Unknown command.</description></entry>
      <entry value="4" name="RAT_RESULT_NO_HANDSHAKE"><description>No RAT_HELLO with a matching protocol version yet.</description></entry>
    </enum>
    <enum name="RAT_CAP" bitmask="true">
      <description>Firmware capabilities (RAT_INFO.capabilities).</description>
      <entry value="1" name="RAT_CAP_LOCKSTEP"><description>Lockstep mode.</description></entry>
      <entry value="2" name="RAT_CAP_TELEMETRY"><description>Per-tick telemetry (RAT_TICK_TELEMETRY).</description></entry>
      <entry value="4" name="RAT_CAP_HIL"><description>Hardware/software-in-the-loop: accepts RAT_HIL_SENSOR, sends RAT_HIL_SERVO.</description></entry>
      <entry value="8" name="RAT_CAP_CALIBRATION"><description>Calibration get/set.</description></entry>
      <entry value="16" name="RAT_CAP_OBS_LAST"><description>Observation mode RAT_OBS_MODE_LAST.</description></entry>
      <entry value="32" name="RAT_CAP_SITL"><description>The firmware runs in the SITL against the twin (not a robot); accepts RAT_CMD_SITL_RESET.</description></entry>
      <entry value="64" name="RAT_CAP_SITL_TRUTH"><description>The SITL sends RAT_SITL_TRUTH after every RAT_CLUSTER_STATE.</description></entry>
      <entry value="256" name="RAT_CAP_RX_TIMEOUT"><description>The parser drops a partial frame that has not completed within about one tick (1 to 2 frames) and re-parses its bytes: no host flush needed.</description></entry>
      <entry value="512" name="RAT_CAP_ARM_SLEW"><description>Arming can slew the servos to neutral at a limited rate (RAT_CONFIG_SET.arm_slew_us).</description></entry>
      <entry value="1024" name="RAT_CAP_RESEND_STATE"><description>RAT_CMD_RESEND_STATE.</description></entry>
      <entry value="2048" name="RAT_CAP_SESSION"><description>Sessions: a RAT_HELLO opens one for its sender; arming, actions, configuration and calibration are accepted from that sender only, inside it.</description></entry>
      <entry value="4096" name="RAT_CAP_SIGNING"><description>MAVLink 2 signing (SHA-256, timestamps): RAT_SETUP_SIGNING pairs a key; with a key, only signed frames may open a session or act in it.</description></entry>
      <entry value="8192" name="RAT_CAP_ESTIMATOR"><description>On-board state estimator (attitude and body velocity from IMU, contacts and servo angles): RAT_OBS_MODE_ESTIMATED.</description></entry>
      <entry value="16384" name="RAT_CAP_IMU_CALIBRATION"><description>IMU calibration (RAT_CALIB_IMU_SET, RAT_CALIB_GET servo 254): the firmware corrects every IMU sample before its estimator.</description></entry>
      <entry value="32768" name="RAT_CAP_FOOT_CALIBRATION"><description>Foot calibration (RAT_CALIB_FEET_SET, RAT_CALIB_GET servo 253): the firmware derives each calibrated foot's contact bit from its force reading and threshold.</description></entry>
      <entry value="65536" name="RAT_CAP_EST_LEGS"><description>The estimator's leg table is uploadable (RAT_EST_LEGS_SET, RAT_CALIB_GET servo 252): the robot's own leg geometry for the leg odometry instead of the twin's.</description></entry>
      <entry value="131072" name="RAT_CAP_EST_SERVO"><description>The estimator's servo model is uploadable (RAT_EST_SERVO_SET, RAT_CALIB_GET servo 251): the robot's servo latency, slew and joint lag for the leg odometry instead of the twin's.</description></entry>
      <entry value="128" name="RAT_CAP_POLICY"><description>The firmware carries an on-board policy (RAT_INFO.policy_id) and accepts RAT_CMD_AUTO_ENTER.</description></entry>
    </enum>
    <enum name="RAT_AUTO" bitmask="true">
      <description>Result bits of one on-board policy step (RAT_AUTO_ACTION.flags).</description>
      <entry value="1" name="RAT_AUTO_TRAPPED"><description>n_air reached the trap threshold: the firmware disarmed.</description></entry>
      <entry value="2" name="RAT_AUTO_FALLEN"><description>Trunk tilt above the fall threshold: the firmware disarmed.</description></entry>
      <entry value="4" name="RAT_AUTO_NAN_ACTION"><description>The policy output was not finite: the previous action is held.</description></entry>
    </enum>
    <enum name="RAT_SEVERITY">
      <description>Severity of RAT_STATUSTEXT (syslog order).</description>
      <entry value="0" name="RAT_SEVERITY_EMERGENCY"><description>System unusable.</description></entry>
      <entry value="3" name="RAT_SEVERITY_ERROR"><description>Error.</description></entry>
      <entry value="4" name="RAT_SEVERITY_WARNING"><description>Warning.</description></entry>
      <entry value="6" name="RAT_SEVERITY_INFO"><description>Information.</description></entry>
      <entry value="7" name="RAT_SEVERITY_DEBUG"><description>Debug.</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="44000" name="RAT_HEARTBEAT">
      <description>Liveness, both ways, 1 Hz. Any valid host frame feeds the firmware watchdog; the host treats a firmware silent for longer than its timeout as a fault.</description>
      <field type="uint32_t" name="tick" default="0">Firmware: tick counter. Host: its own counter (informative).</field>
      <field type="uint16_t" name="flags" default="0" enum="RAT_FLAG" display="bitmask">Firmware: current status flags. Host: 0.</field>
      <field type="uint8_t" name="node" default="0" enum="RAT_NODE">Sender.</field>
      <field type="uint8_t" name="state" default="0" enum="RAT_STATE">Firmware: state. Host: 0.</field>
    </message>
    <message id="44001" name="RAT_HELLO">
      <description>Host -> firmware: start of the handshake. The firmware answers RAT_INFO.</description>
      <field type="uint32_t" name="nonce">Arbitrary value, echoed in RAT_INFO.</field>
      <field type="uint16_t" name="protocol_version">RAT_PROTOCOL_VERSION of the host.</field>
    </message>
    <message id="44002" name="RAT_INFO">
      <description>Firmware -> host: answer to RAT_HELLO.</description>
      <field type="uint32_t" name="nonce">Nonce of the RAT_HELLO answered.</field>
      <field type="uint32_t" name="firmware_version">Firmware version, major &lt;&lt; 16 | minor &lt;&lt; 8 | patch.</field>
      <field type="uint32_t" name="robot_id">Robot identifier (0 = SITL / unknown).</field>
      <field type="uint32_t" name="capabilities" enum="RAT_CAP" display="bitmask">Capabilities.</field>
      <field type="uint32_t" name="calibration_hash">FNV-1a 32 hash of the servo calibration table (docs/protocol.md).</field>
      <field type="float" name="tick_hz" units="Hz">Tick (servo frame) rate.</field>
      <field type="uint16_t" name="protocol_version">RAT_PROTOCOL_VERSION of the firmware.</field>
      <field type="uint16_t" name="watchdog_ticks">Watchdog timeout in ticks (0 = off).</field>
      <field type="uint8_t" name="servo_count">Number of servos.</field>
      <field type="uint8_t" name="n_step">Ticks per cluster.</field>
      <field type="uint8_t" name="obs_mode" enum="RAT_OBS_MODE">Observation mode.</field>
      <field type="uint8_t" name="state" enum="RAT_STATE">Current state.</field>
      <extensions/>
      <field type="char[16]" name="policy_id">Id of the on-board policy (16 hex digits, the first of its ONNX file's SHA-256; empty without RAT_CAP_POLICY).</field>
      <field type="uint16_t" name="flags" enum="RAT_FLAG" display="bitmask">Current status flags (LOCKSTEP: lockstep is on; HANDSHAKE, WATCHDOG, FAULT, AUTONOMOUS).</field>
      <field type="uint32_t" name="session_nonce">Nonce of the RAT_HELLO that opened the current session (0: none). Equal to nonce: this hello opened it; a paired firmware opens none for an unsigned hello.</field>
      <field type="uint32_t" name="challenge">The nonce the next RAT_HELLO must carry to open a session on a paired robot (signed); drawn by the firmware from its entropy at boot and again whenever a session opens, so a recorded hello never opens one (docs/protocol.md section 13).</field>
    </message>
    <message id="44003" name="RAT_COMMAND">
      <description>Host -> firmware: state machine and housekeeping commands. Answered by RAT_COMMAND_ACK.</description>
      <field type="uint8_t" name="command" enum="RAT_CMD">Command.</field>
      <extensions/>
      <field type="uint32_t" name="param">Command parameter (RAT_CMD_SITL_RESET: the seed); 0 for the other commands.</field>
    </message>
    <message id="44004" name="RAT_COMMAND_ACK">
      <description>Firmware -> host: result of a RAT_COMMAND or RAT_CONFIG_SET.</description>
      <field type="uint32_t" name="tick">Firmware tick counter.</field>
      <field type="uint16_t" name="flags" enum="RAT_FLAG" display="bitmask">Status flags after the command.</field>
      <field type="uint8_t" name="command">RAT_CMD value, or 0 for RAT_CONFIG_SET.</field>
      <field type="uint8_t" name="result" enum="RAT_RESULT">Result.</field>
      <field type="uint8_t" name="state" enum="RAT_STATE">State after the command.</field>
    </message>
    <message id="44005" name="RAT_CONFIG_SET">
      <description>Host -> firmware: set the run configuration. Only while DISARMED; answered by RAT_COMMAND_ACK (command 0) and, if accepted, RAT_CONFIG.</description>
      <field type="uint16_t" name="watchdog_ticks">Watchdog timeout in ticks (0 = off).</field>
      <field type="uint8_t" name="n_step">Ticks per cluster, 1..16.</field>
      <field type="uint8_t" name="obs_mode" enum="RAT_OBS_MODE">Observation mode.</field>
      <field type="uint8_t" name="lockstep">1 = lockstep (wait for each action), 0 = free running (hold and flag).</field>
      <field type="uint8_t" name="telemetry">1 = send RAT_TICK_TELEMETRY every tick, 0 = off.</field>
      <field type="uint8_t" name="hil" default="0">1 = send RAT_HIL_SERVO every tick, 0 = off.</field>
      <extensions/>
      <field type="uint16_t" name="arm_slew_us" units="us">Arm slew: after an arm the pulses move from where they were last commanded to neutral (and to the first actions) by at most this much per tick; 0 = jump (default).</field>
    </message>
    <message id="44006" name="RAT_CONFIG">
      <description>Firmware -> host: the effective run configuration.</description>
      <field type="float" name="tick_hz" units="Hz">Tick rate (fixed by the firmware).</field>
      <field type="uint16_t" name="watchdog_ticks">Watchdog timeout in ticks (0 = off).</field>
      <field type="uint8_t" name="n_step">Ticks per cluster.</field>
      <field type="uint8_t" name="obs_mode" enum="RAT_OBS_MODE">Observation mode.</field>
      <field type="uint8_t" name="lockstep">Lockstep on/off.</field>
      <field type="uint8_t" name="telemetry">Per-tick telemetry on/off.</field>
      <field type="uint8_t" name="hil">RAT_HIL_SERVO on/off.</field>
      <extensions/>
      <field type="uint16_t" name="arm_slew_us" units="us">Arm slew per tick (0 = jump).</field>
    </message>
    <message id="44010" name="RAT_ACTION">
      <description>Host -> firmware: the action of one cluster. Taken at the next cluster boundary; the newest one wins.</description>
      <field type="uint32_t" name="cluster_id">Cluster id chosen by the host (normally increasing by one).</field>
      <field type="float[8]" name="action">Normalised servo angles in [-1, 1]; q = a * pi/2 rad. Servo order.</field>
    </message>
    <message id="44011" name="RAT_CLUSTER_STATE">
      <description>Firmware -> host: the product of one cluster, sent after its last tick.</description>
      <field type="uint32_t" name="cluster_id">Id of the action the cluster executed (the held action's id if RAT_FLAG_LATE).</field>
      <field type="uint32_t" name="tick">Firmware tick counter after the cluster's last tick.</field>
      <field type="float[3]" name="vel" units="m/s">Mean (or last) trunk velocity, body frame.</field>
      <field type="float[3]" name="gyro" units="rad/s">Mean (or last) angular velocity, body frame.</field>
      <field type="float[4]" name="quat">Mean (or last) orientation quaternion (w, x, y, z); not renormalised.</field>
      <field type="uint16_t" name="flags" enum="RAT_FLAG" display="bitmask">Flags of this cluster.</field>
      <field type="uint16_t" name="n_air">Consecutive clusters (this one included) with no foot contact.</field>
      <field type="uint8_t" name="contacts" enum="RAT_FOOT" display="bitmask">OR (or last) of the foot contacts over the cluster.</field>
      <field type="uint8_t" name="n_ticks">Ticks in the cluster.</field>
    </message>
    <message id="44012" name="RAT_TICK_TELEMETRY">
      <description>Firmware -> host: one tick's raw sample and applied servo pulses, every tick while telemetry is on.</description>
      <field type="uint32_t" name="tick">Firmware tick counter of this tick.</field>
      <field type="uint32_t" name="cluster_id">Id of the cluster this tick belongs to.</field>
      <field type="float[3]" name="acc" units="m/s/s">Accelerometer, body frame.</field>
      <field type="float[3]" name="gyro" units="rad/s">Gyroscope, body frame.</field>
      <field type="float[3]" name="vel" units="m/s">Velocity, body frame.</field>
      <field type="float[4]" name="quat">Orientation quaternion (w, x, y, z).</field>
      <field type="float[4]" name="foot_force">Foot force (N) or raw foot sensor value, foot order.</field>
      <field type="uint16_t[8]" name="servo_us" units="us">Applied servo pulse widths (0 = off), servo order.</field>
      <field type="uint16_t" name="flags" enum="RAT_FLAG" display="bitmask">Flags.</field>
      <field type="uint8_t" name="contacts" enum="RAT_FOOT" display="bitmask">Foot contacts of this tick.</field>
      <field type="uint8_t" name="tick_in_cluster">1-based index of this tick in its cluster (0 outside RUNNING).</field>
      <field type="uint8_t" name="state" enum="RAT_STATE">State.</field>
    </message>
    <message id="44013" name="RAT_AUTO_ACTION">
      <description>Firmware -> host, autonomous mode: the on-board policy's step after a cluster, sent right after its RAT_CLUSTER_STATE.</description>
      <field type="uint32_t" name="cluster_id">cluster_id of the RAT_CLUSTER_STATE whose state the policy used.</field>
      <field type="uint32_t" name="tick">tick of that RAT_CLUSTER_STATE.</field>
      <field type="uint32_t" name="steps">Policy steps since RAT_CMD_AUTO_ENTER (this one included).</field>
      <field type="float[23]" name="state">The state s_t built on board (a_t, r, V_vel, V_gyro, V_Q, c_F).</field>
      <field type="float[8]" name="action">The policy's next action: the action of cluster cluster_id + 1 (the previous one if RAT_AUTO_NAN_ACTION).</field>
      <field type="uint8_t" name="flags" enum="RAT_AUTO" display="bitmask">Result bits.</field>
    </message>
    <message id="44020" name="RAT_HIL_SENSOR">
      <description>Host (twin) -> firmware: one tick's sensor sample, for SITL and HITL. The port feeds it to the next tick.</description>
      <field type="uint32_t" name="tick">Host's tick counter of this sample.</field>
      <field type="float[3]" name="acc" units="m/s/s">Accelerometer, body frame.</field>
      <field type="float[3]" name="gyro" units="rad/s">Gyroscope, body frame.</field>
      <field type="float[3]" name="vel" units="m/s">Velocity, body frame.</field>
      <field type="float[4]" name="quat">Orientation quaternion (w, x, y, z).</field>
      <field type="float[4]" name="foot_force">Foot force (N), foot order.</field>
      <field type="uint8_t" name="contacts" enum="RAT_FOOT" display="bitmask">Foot contacts.</field>
    </message>
    <message id="44021" name="RAT_HIL_SERVO">
      <description>Firmware -> host (twin): the servo pulses applied in one tick, every consumed tick while hil is on.</description>
      <field type="uint32_t" name="tick">Firmware tick counter of this tick.</field>
      <field type="uint32_t" name="hil_tick">Tick of the RAT_HIL_SENSOR sample consumed by this tick.</field>
      <field type="uint32_t" name="cluster_id">Cluster id of this tick.</field>
      <field type="uint16_t[8]" name="servo_us" units="us">Applied pulse widths (0 = off), servo order.</field>
      <field type="uint16_t" name="flags" enum="RAT_FLAG" display="bitmask">Flags.</field>
      <field type="uint8_t" name="state" enum="RAT_STATE">State.</field>
    </message>
    <message id="44022" name="RAT_HIL_FRAME">
      <description>HITL simulator bus only (a board's second UART, never the host link), board -> simulator: its report after each half of a frame (phase 1 after ratfw_tick_begin, followed by RAT_HIL_SERVO when a tick was opened; phase 2 after ratfw_tick_end; phase 4 after a RAT_HIL_CLOCK feed), with instruction counts.</description>
      <field type="uint32_t" name="frame">Frame number (the simulator's; in timer mode the board's).</field>
      <field type="uint32_t" name="host_bytes">Host-link bytes received so far.</field>
      <field type="uint32_t" name="tick">Ticks consumed after this phase.</field>
      <field type="uint32_t" name="cluster_id">Cluster id of the frame's tick.</field>
      <field type="uint32_t" name="episode">Arms so far (an episode starts at each arm).</field>
      <field type="uint32_t" name="seed">Seed of the RAT_CMD_SITL_RESET taken at the last arm (if seeded).</field>
      <field type="uint32_t" name="insn_begin">Instructions in ratfw_tick_begin of this frame.</field>
      <field type="uint32_t" name="insn_end">Instructions in ratfw_tick_end of this frame.</field>
      <field type="uint32_t" name="insn_rx">Instructions in ratfw_rx since the previous report.</field>
      <field type="uint32_t" name="insn_policy">Instructions in the on-board policy step of this frame.</field>
      <field type="uint32_t" name="insn_estimator">Instructions in the on-board state estimator step (ratfw_est_step) of this frame (the core runs it on every tick from power-up, armed or not, whatever the observation mode).</field>
      <field type="uint16_t" name="rx_frames">Valid host frames those ratfw_rx calls parsed.</field>
      <field type="uint16_t" name="flags" enum="RAT_FLAG" display="bitmask">ratfw_flags() after this phase.</field>
      <field type="uint8_t" name="phase">1 after tick_begin, 2 after tick_end, 4 after a feed, 5 booted (the UARTs are on: the simulator may send), 6 the bus moved to semihosting (result 1) or could not (0).</field>
      <field type="uint8_t" name="result">The RATFW_STEP_* result of this phase.</field>
      <field type="uint8_t" name="state" enum="RAT_STATE">State after this phase.</field>
      <field type="uint8_t" name="tick_in_cluster">1..n_step in a cluster, else 0.</field>
      <field type="uint8_t" name="seeded">1 if the last arm took a RAT_CMD_SITL_RESET seed.</field>
    </message>
    <message id="44023" name="RAT_HIL_CLOCK">
      <description>HITL simulator bus only, simulator -> board: the frame clock. The first one picks the board's clock (command 3: its own timer; else the simulator's).</description>
      <field type="uint32_t" name="frame">Frame number.</field>
      <field type="uint32_t" name="host_bytes">Host-link bytes the simulator forwarded to the board before this; the board feeds exactly those to the core first.</field>
      <field type="uint8_t" name="command">0 run a frame, 3 run on the board's timer instead, 4 only feed the host bytes, 6 move the bus to the semihosting named pipes hitl_to_board / hitl_from_board (QEMU: a whole message per call instead of a byte per USART round trip), frame = the firmware's initial lockstep setting (0/1).</field>
    </message>
    <message id="44030" name="RAT_STATUSTEXT">
      <description>Firmware -> host: human-readable event (state changes, faults, watchdog).</description>
      <field type="uint32_t" name="tick">Firmware tick counter.</field>
      <field type="uint8_t" name="severity" enum="RAT_SEVERITY">Severity.</field>
      <field type="char[50]" name="text">Text, NUL-terminated if shorter than 50.</field>
    </message>
    <message id="44031" name="RAT_STATUS">
      <description>Firmware -> host: state and counters, 1 Hz with the heartbeat and on RAT_CMD_GET_STATUS.</description>
      <field type="uint32_t" name="tick">Firmware tick counter.</field>
      <field type="uint32_t" name="rx_frames">Valid frames received.</field>
      <field type="uint32_t" name="rx_errors">Frames dropped by the parser (CRC, length, unknown id).</field>
      <field type="uint32_t" name="seq_skipped">Host frames missing according to sequence numbers.</field>
      <field type="uint32_t" name="seq_repeated">Host frames with a repeated sequence number.</field>
      <field type="uint32_t" name="late_clusters">Clusters that held the previous action.</field>
      <field type="uint32_t" name="rejected_actions">Actions rejected (non-finite).</field>
      <field type="uint32_t" name="tx_dropped">Outgoing frames dropped (TX buffer full).</field>
      <field type="uint16_t" name="flags" enum="RAT_FLAG" display="bitmask">Status flags.</field>
      <field type="uint16_t" name="watchdog_trips">Watchdog trips.</field>
      <field type="uint8_t" name="state" enum="RAT_STATE">State.</field>
      <field type="uint8_t" name="fault" enum="RAT_FAULT">Fault code (RAT_FAULT_NONE unless FAULT).</field>
      <extensions/>
      <field type="uint32_t" name="rx_timeouts">Partial frames dropped because they did not complete within about one tick (also counted in rx_errors).</field>
      <field type="uint32_t" name="repeated_actions">Repeated RAT_ACTIONs dropped.</field>
      <field type="uint32_t" name="rx_unsigned">Frames refused because they were not signed while the firmware is paired.</field>
      <field type="uint32_t" name="rx_bad_signature">Signed frames refused because the signature was wrong (another key, altered).</field>
      <field type="uint32_t" name="rx_replayed">Correctly signed frames refused because their timestamp was not newer than the last one of their stream (a replay).</field>
      <field type="uint32_t" name="rx_foreign">Valid frames from a sender other than the session's host (ignored; they do not feed the watchdog).</field>
      <field type="uint32_t" name="no_session">Requests refused because no session was open (arm, actions, configuration, calibration).</field>
      <field type="uint32_t" name="rate_limited">Clusters whose action the firmware's change limit limited.</field>
      <field type="uint32_t" name="sessions">Sessions opened since boot.</field>
      <field type="uint32_t" name="unsigned_stops">Unsigned or foreign DISARM / FAULT commands obeyed (a stop is always allowed: it fails safe).</field>
      <field type="uint32_t" name="rx_future">Correctly signed frames refused because their timestamp (CAN: counter) is too far ahead of the newest accepted (not adopted; docs/protocol.md section 13).</field>
    </message>
    <message id="44040" name="RAT_CALIB_GET">
      <description>Host -> firmware: request RAT_CALIB for one servo (255 = all servos, one RAT_CALIB each; 254 = the IMU calibration, one RAT_CALIB_IMU, with RAT_CAP_IMU_CALIBRATION; 253 = the foot calibration, one RAT_CALIB_FEET, with RAT_CAP_FOOT_CALIBRATION; 252 = the estimator's leg table, 12 RAT_EST_LEGS, row 0 first, with RAT_CAP_EST_LEGS; 251 = the estimator's servo model, one RAT_EST_SERVO, with RAT_CAP_EST_SERVO).</description>
      <field type="uint8_t" name="servo">Servo index 0..7, 255 (all servos), 254 (the IMU), 253 (the feet), 252 (the estimator's leg table) or 251 (its servo model).</field>
    </message>
    <message id="44041" name="RAT_CALIB_SET">
      <description>Host -> firmware: set one servo's calibration. Only while DISARMED; always answered by RAT_CALIB (the effective values and the result).</description>
      <field type="float" name="centre_us" units="us">Pulse width at angle 0.</field>
      <field type="float" name="us_per_rad">Pulse width change per radian (us/rad), positive.</field>
      <field type="float" name="min_rad" units="rad">Lower angle limit.</field>
      <field type="float" name="max_rad" units="rad">Upper angle limit.</field>
      <field type="uint16_t" name="min_us" units="us">Lower pulse limit.</field>
      <field type="uint16_t" name="max_us" units="us">Upper pulse limit.</field>
      <field type="uint8_t" name="servo">Servo index 0..7.</field>
      <field type="int8_t" name="direction">+1 or -1.</field>
    </message>
    <message id="44042" name="RAT_CALIB">
      <description>Firmware -> host: one servo's calibration (answer to RAT_CALIB_GET and RAT_CALIB_SET).</description>
      <field type="uint32_t" name="calibration_hash">Hash of the whole table after this change.</field>
      <field type="float" name="centre_us" units="us">Pulse width at angle 0.</field>
      <field type="float" name="us_per_rad">Pulse width change per radian (us/rad).</field>
      <field type="float" name="min_rad" units="rad">Lower angle limit.</field>
      <field type="float" name="max_rad" units="rad">Upper angle limit.</field>
      <field type="uint16_t" name="min_us" units="us">Lower pulse limit.</field>
      <field type="uint16_t" name="max_us" units="us">Upper pulse limit.</field>
      <field type="uint8_t" name="servo">Servo index.</field>
      <field type="int8_t" name="direction">+1 or -1.</field>
      <field type="uint8_t" name="result" default="0" enum="RAT_RESULT">RAT_RESULT_ACCEPTED, or why a RAT_CALIB_SET was refused (values unchanged).</field>
    </message>
    <message id="44043" name="RAT_CALIB_IMU_SET">
      <description>Host -> firmware: set the IMU calibration, applied to every IMU sample before the estimator: gyro - gyro_bias; (acc - acc_offset) / acc_scale; both then rotated by mounting (IMU frame -> trunk frame). Only while DISARMED; always answered by RAT_CALIB_IMU (the effective values and the result). Identity (zeros, ones, quaternion 1 0 0 0) leaves the samples unchanged.</description>
      <field type="float[3]" name="gyro_bias" units="rad/s">Gyro bias, IMU frame, subtracted.</field>
      <field type="float[3]" name="acc_offset" units="m/s/s">Accelerometer offset, IMU frame, subtracted.</field>
      <field type="float[3]" name="acc_scale">Accelerometer scale per IMU axis (divided by), 0.5..2.</field>
      <field type="float[4]" name="mounting">Unit quaternion (w, x, y, z): IMU frame -> trunk frame.</field>
    </message>
    <message id="44044" name="RAT_CALIB_IMU">
      <description>Firmware -> host: the IMU calibration (answer to RAT_CALIB_IMU_SET and to RAT_CALIB_GET servo 254).</description>
      <field type="uint32_t" name="imu_calibration_hash">FNV-1a 32 of the IMU calibration (13 float32 little-endian: gyro_bias, acc_offset, acc_scale, mounting).</field>
      <field type="float[3]" name="gyro_bias" units="rad/s">Gyro bias, IMU frame.</field>
      <field type="float[3]" name="acc_offset" units="m/s/s">Accelerometer offset, IMU frame.</field>
      <field type="float[3]" name="acc_scale">Accelerometer scale per IMU axis.</field>
      <field type="float[4]" name="mounting">Unit quaternion (w, x, y, z): IMU frame -> trunk frame.</field>
      <field type="uint8_t" name="result" default="0" enum="RAT_RESULT">RAT_RESULT_ACCEPTED, or why a RAT_CALIB_IMU_SET was refused (values unchanged).</field>
    </message>
    <message id="44045" name="RAT_CALIB_FEET_SET">
      <description>Host -> firmware: set the foot calibration, a contact threshold per foot: contact bit k = foot_force[k] > threshold[k] (the sample's reading, as RAT_TICK_TELEMETRY reports it) instead of the port's contact bit. NaN = no threshold for that foot (the port's bit, the default). Only while DISARMED; always answered by RAT_CALIB_FEET (the effective values and the result).</description>
      <field type="float[4]" name="threshold" units="N">Contact threshold per foot (FL, FR, RL, RR) in the sensor's reading, |threshold| at most 1000, or NaN.</field>
    </message>
    <message id="44046" name="RAT_CALIB_FEET">
      <description>Firmware -> host: the foot calibration (answer to RAT_CALIB_FEET_SET and to RAT_CALIB_GET servo 253).</description>
      <field type="uint32_t" name="foot_calibration_hash">FNV-1a 32 of the foot calibration (4 float32 little-endian, thresholds FL, FR, RL, RR; a NaN as 0x7FC00000).</field>
      <field type="float[4]" name="threshold" units="N">Contact threshold per foot (FL, FR, RL, RR), NaN = the port's contact bit.</field>
      <field type="uint8_t" name="result" default="0" enum="RAT_RESULT">RAT_RESULT_ACCEPTED, or why a RAT_CALIB_FEET_SET was refused (values unchanged).</field>
    </message>
    <message id="44047" name="RAT_EST_LEGS_SET">
      <description>Host -> firmware: set one row of the on-board estimator's leg table: the foot tip of leg row / 3 (FL, FR, RL, RR), axis row % 3 (x, y, z; m, trunk frame) as a cubic polynomial in the leg's (hip, reel) servo angles (rad), coefficients of 1, h, r, h^2, hr, r^2, h^3, h^2 r, h r^2, r^3. The robot's legs (rat_hil.sim.fit_legs on its twin profile); the default is the twin's generated table. Only while DISARMED; always answered by RAT_EST_LEGS (the row as the firmware now holds it and the result). The firmware uses each row as it arrives: upload all 12, then check the hash.</description>
      <field type="float[10]" name="coef">The row's coefficients, each finite with magnitude at most 1.</field>
      <field type="uint8_t" name="row">Row 0..11 = 3 * leg + axis.</field>
    </message>
    <message id="44048" name="RAT_EST_LEGS">
      <description>Firmware -> host: one row of the estimator's leg table (answer to RAT_EST_LEGS_SET and, 12 of them, to RAT_CALIB_GET servo 252).</description>
      <field type="uint32_t" name="leg_table_hash">FNV-1a 32 of the whole table after this change (120 float32 little-endian, rows 0..11, coefficients in order).</field>
      <field type="float[10]" name="coef">The row's coefficients (all 0 for an invalid row).</field>
      <field type="uint8_t" name="row">Row 0..11.</field>
      <field type="uint8_t" name="result" default="0" enum="RAT_RESULT">RAT_RESULT_ACCEPTED, or why a RAT_EST_LEGS_SET was refused (table unchanged).</field>
    </message>
    <message id="44049" name="RAT_EST_SERVO_SET">
      <description>Host -> firmware: set the on-board estimator's servo model, the robot's servos as its leg odometry predicts them from the commands (hobby servos report no angle): each command acts latency_ticks later, its set point slews at speed_rad_s and the joint lags it by joint_tau_s (first order). The robot's servos (EstimatorParams.with_servo_of on its twin profile); the default is the legacy twin's (generated). Only while DISARMED; always answered by RAT_EST_SERVO (the model the firmware now holds and the result). Kept across episodes; the attitude filter is not reset.</description>
      <field type="float" name="speed_rad_s" units="rad/s">Set point slew speed, finite, above 0 and at most 1000.</field>
      <field type="float" name="joint_tau_s" units="s">Joint lag time constant, finite, 0..1.</field>
      <field type="uint8_t" name="latency_ticks">Ticks between a command and the servo acting on it, 0..3.</field>
    </message>
    <message id="44051" name="RAT_EST_SERVO">
      <description>Firmware -> host: the estimator's servo model (answer to RAT_EST_SERVO_SET and to RAT_CALIB_GET servo 251).</description>
      <field type="uint32_t" name="servo_model_hash">FNV-1a 32 of the model after this change (speed_rad_s and joint_tau_s as float32 little-endian, then latency_ticks as one byte).</field>
      <field type="float" name="speed_rad_s" units="rad/s">Set point slew speed in use.</field>
      <field type="float" name="joint_tau_s" units="s">Joint lag time constant in use.</field>
      <field type="uint8_t" name="latency_ticks">Command latency in use, ticks.</field>
      <field type="uint8_t" name="result" default="0" enum="RAT_RESULT">RAT_RESULT_ACCEPTED, or why a RAT_EST_SERVO_SET was refused (model unchanged).</field>
      <field type="uint8_t" name="refused" default="0">With RAT_RESULT_INVALID, the values out of range: bit 0 speed_rad_s, bit 1 joint_tau_s, bit 2 latency_ticks; else 0.</field>
    </message>
    <message id="44060" name="RAT_SETUP_SIGNING">
      <description>Host -> firmware (rat-hil pair): set the MAVLink 2 signing key. Accepted while DISARMED from an unpaired firmware, or signed with the current key; answered by RAT_COMMAND_ACK (command RAT_CMD_SETUP_SIGNING). The port stores the key (SITL: a file, MCU: flash). An all-zero key unpairs (signed with the current key only).</description>
      <field type="uint64_t" name="initial_timestamp">MAVLink signing timestamp (10 us units since 2015-01-01 UTC) the firmware starts from.</field>
      <field type="uint8_t[32]" name="secret_key">The new secret key.</field>
    </message>
    <message id="44050" name="RAT_SITL_TRUTH">
      <description>SITL (component 200 of system 1) -> host: the twin's ground truth at the end of a cluster, sent right after its RAT_CLUSTER_STATE. A robot never sends it.</description>
      <field type="double[3]" name="position" units="m">Trunk position, world frame.</field>
      <field type="double" name="forward_distance" units="m">Trunk x displacement since the start of the episode.</field>
      <field type="double" name="end_mark_x" units="m">x of the scene's end mark (course end), world frame.</field>
      <field type="uint32_t" name="cluster_id">cluster_id of the RAT_CLUSTER_STATE this belongs to.</field>
      <field type="uint32_t" name="tick">tick of the RAT_CLUSTER_STATE this belongs to.</field>
      <field type="uint32_t" name="episode">SITL episode (1 for the first arm, +1 per arm).</field>
    </message>
    <message id="44070" name="RAT_BOARD_STATUS">
      <description>Firmware port (component 2 of system 1) -> host, 1 Hz and when the board's safe state changes: what the board layer found and how its drivers fare (rat-hil doctor; docs/hardware.md). Sent by ports whose board has the drivers of firmware/drivers (the Linux port, rat-hil sitl --devices); other ports never send it.</description>
      <field type="uint32_t" name="tick">Firmware tick counter.</field>
      <field type="uint32_t" name="board_ticks">Board ticks run since boot.</field>
      <field type="uint32_t" name="bad_ticks">Board ticks with a driver fault since boot.</field>
      <field type="uint32_t" name="safe_entries">Times the board went to its safe state (servos full-off).</field>
      <field type="uint32_t" name="i2c_xfers">I2C transfers tried since boot.</field>
      <field type="uint32_t" name="i2c_failed">I2C transfers that failed since boot.</field>
      <field type="uint32_t" name="fifo_overflows">IMU FIFO overflows (each recovered by a FIFO reset).</field>
      <field type="uint32_t" name="imu_frames">IMU FIFO frames read since boot.</field>
      <field type="uint32_t[10]" name="faults">Driver faults since boot by kind, summed over the drivers: NACK, timeout, bus stuck, argument, wrong WHO_AM_I, FIFO overflow, device reset, no data, not ready, verify (enum ratdrv_err -1 .. -10).</field>
      <field type="float" name="pwm_hz" units="Hz">PWM rate of the servo board from the prescale it holds (0: not initialised).</field>
      <field type="float" name="imu_rate_hz" units="Hz">IMU sample rate as configured (0: not initialised).</field>
      <field type="float" name="imu_frames_per_tick">FIFO frames averaged into the last tick's sample.</field>
      <field type="float[4]" name="foot_v" units="V">Foot sensor readings FL, FR, RL, RR (ADC volts; GPIO: 1 pressed, 0 released).</field>
      <field type="float[4]" name="foot_force" units="N">The same as the force the firmware gets.</field>
      <field type="uint8_t" name="devices" display="bitmask">Devices up: 1 servo board (PCA9685), 2 IMU (MPU-6050 family), 4 foot ADC (ADS1x15), 8 GPIO feet, 16 PCA9685 OE line wired.</field>
      <field type="uint8_t" name="pwm_addr">7-bit I2C address of the servo board.</field>
      <field type="uint8_t" name="imu_addr">7-bit I2C address of the IMU.</field>
      <field type="uint8_t" name="adc_addr">7-bit I2C address of the foot ADC (0: none).</field>
      <field type="uint8_t" name="who_am_i">What the IMU's WHO_AM_I read at the last init.</field>
      <field type="uint8_t" name="pwm_prescale">The servo board's PRE_SCALE.</field>
      <field type="uint8_t" name="adc_variant">Foot ADC: 0 ADS1015, 1 ADS1115, 255 none.</field>
      <field type="uint8_t" name="feet_kind">Foot sensors: 0 none, 1 ADC, 2 GPIO switches.</field>
      <field type="uint8_t" name="safe">1: the board is in its safe state (servos full-off, latched until recovered).</field>
      <field type="uint8_t" name="reason">Why: 0 none, 1 servo board init, 2 IMU init, 3 foot ADC init, 4 servo board reset, 5 bad ticks in a row.</field>
      <field type="int8_t" name="last_error">The last driver fault (enum ratdrv_err, 0 none).</field>
      <field type="uint8_t" name="contacts" display="bitmask">The port's contact bits of the last tick (bit k foot k).</field>
    </message>
  </messages>
</mavlink>
