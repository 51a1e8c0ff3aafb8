<?xml version="1.0"?>
<!--
  boatland's MAVLink dialect: the controller's status for a ground station, the simulator's
  ground truth and touchdown report, and the command that starts or aborts the landing mission.
  Message and command ids 42100 and up (42000 and 42001 are ICAROUS', pulled in by
  ardupilotmega.xml; 42100.. were free in every dialect we checked).
  common.xml, standard.xml and minimal.xml beside this file are pinned copies (see README.md).
-->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>0</dialect>
  <enums>
    <enum name="BOATLAND_PHASE">
      <description>Phase of boatland's landing mission (the controller core's mission::Phase).</description>
      <entry value="0" name="BOATLAND_PHASE_IDLE">
        <description>Not running: zero setpoint.</description>
      </entry>
      <entry value="1" name="BOATLAND_PHASE_EXPLORE">
        <description>No target: searching, climbing to regain the view.</description>
      </entry>
      <entry value="2" name="BOATLAND_PHASE_ALIGN">
        <description>Tracking the target horizontally (ramp + PID), estimating the boat's velocity.</description>
      </entry>
      <entry value="3" name="BOATLAND_PHASE_LAND">
        <description>Descending on the tanh profile while tracking.</description>
      </entry>
      <entry value="4" name="BOATLAND_PHASE_TOUCHDOWN">
        <description>On the deck: zero setpoint, disarm requested.</description>
      </entry>
      <entry value="5" name="BOATLAND_PHASE_ABORT">
        <description>Stopped by a command or a failure; the vehicle is handed back to the autopilot's hold.</description>
      </entry>
    </enum>
    <enum name="BOATLAND_MARKER">
      <description>Which markers of the deck board carried the target estimate.</description>
      <entry value="0" name="BOATLAND_MARKER_NONE">
        <description>No marker (no target, or predicted only).</description>
      </entry>
      <entry value="1" name="BOATLAND_MARKER_LARGE">
        <description>Only the large tag.</description>
      </entry>
      <entry value="2" name="BOATLAND_MARKER_SMALL">
        <description>Only the small tag(s).</description>
      </entry>
      <entry value="3" name="BOATLAND_MARKER_BOTH">
        <description>Large and small tags jointly, as one rigid board.</description>
      </entry>
      <entry value="4" name="BOATLAND_MARKER_EXTERNAL">
        <description>An external detector (LANDING_TARGET).</description>
      </entry>
    </enum>
    <enum name="MAV_CMD">
      <entry value="42100" name="MAV_CMD_BOATLAND_LANDING" hasLocation="false" isDestination="false">
        <description>Start or abort boatland's landing mission (sent to the companion computer, component 191).</description>
        <param index="1" label="Action" minValue="0" maxValue="1" increment="1">1: start the landing mission, 0: abort it (hold position, hand back to the autopilot).</param>
        <param index="2" reserved="true" default="0"/>
        <param index="3" reserved="true" default="0"/>
        <param index="4" reserved="true" default="0"/>
        <param index="5" reserved="true" default="0"/>
        <param index="6" reserved="true" default="0"/>
        <param index="7" reserved="true" default="0"/>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="42100" name="BOATLAND_STATUS">
      <description>boatland controller status, sent by the companion computer for a ground station at the control rate or slower.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time since the daemon started.</field>
      <field type="uint8_t" name="phase" enum="BOATLAND_PHASE">Mission phase.</field>
      <field type="float" name="target_x" units="m">Target position in the level body frame (x forward along the heading), NaN when there is no target.</field>
      <field type="float" name="target_y" units="m">Target position in the level body frame (y right), NaN when there is no target.</field>
      <field type="float" name="target_z" units="m">Target position in the level body frame (z down), NaN when there is no target.</field>
      <field type="float" name="boat_vn" units="m/s">Estimated boat velocity, north, NaN when unknown.</field>
      <field type="float" name="boat_ve" units="m/s">Estimated boat velocity, east, NaN when unknown.</field>
      <field type="float" name="boat_vd" units="m/s">Estimated boat velocity, down, NaN when unknown.</field>
      <field type="float" name="kp">Horizontal PID proportional gain in use.</field>
      <field type="float" name="ki">Horizontal PID integral gain in use.</field>
      <field type="float" name="kd">Horizontal PID derivative gain in use.</field>
      <field type="float" name="beta" units="s">Ramp duration in use (paper's beta).</field>
      <field type="uint8_t" name="marker" enum="BOATLAND_MARKER">Markers that carried the last detection.</field>
      <field type="float" name="detection_age" units="s">Time since the last target detection, NaN if none yet.</field>
    </message>
    <message id="42101" name="BOATLAND_SIM_TRUTH">
      <description>Ground truth of the simulated world, sent by boatland's mock autopilot. Local NED frame of the simulator.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulation time.</field>
      <field type="float" name="x" units="m">Drone position, north.</field>
      <field type="float" name="y" units="m">Drone position, east.</field>
      <field type="float" name="z" units="m">Drone position, down.</field>
      <field type="float" name="vx" units="m/s">Drone velocity, north.</field>
      <field type="float" name="vy" units="m/s">Drone velocity, east.</field>
      <field type="float" name="vz" units="m/s">Drone velocity, down.</field>
      <field type="float" name="roll" units="rad">Drone roll.</field>
      <field type="float" name="pitch" units="rad">Drone pitch.</field>
      <field type="float" name="yaw" units="rad">Drone yaw.</field>
      <field type="float" name="boat_x" units="m">Boat (landing target) position, north.</field>
      <field type="float" name="boat_y" units="m">Boat (landing target) position, east.</field>
      <field type="float" name="boat_z" units="m">Boat (landing target, deck surface) position, down.</field>
      <field type="float" name="boat_vx" units="m/s">Boat velocity, north.</field>
      <field type="float" name="boat_vy" units="m/s">Boat velocity, east.</field>
      <field type="float" name="boat_vz" units="m/s">Boat velocity, down.</field>
      <field type="float" name="boat_yaw" units="rad">Boat heading.</field>
    </message>
    <message id="42102" name="BOATLAND_TOUCHDOWN">
      <description>Touchdown report of the simulated world, sent once by boatland's mock autopilot at first contact.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulation time of first contact.</field>
      <field type="uint8_t" name="success">1 if the landing counts as a success (SPEC definition: on the deck, vertical speed and tilt within limits, in time), else 0.</field>
      <field type="uint8_t" name="on_deck">1 if first contact was with the deck, 0 if with the water.</field>
      <field type="float" name="landing_error" units="m">Horizontal distance from the drone's centre to the board's centre at first contact, deck frame.</field>
      <field type="float" name="vertical_speed" units="m/s">Vertical speed relative to the deck at contact, positive down.</field>
      <field type="float" name="vertical_accel" units="m/s/s">Vertical acceleration at contact, positive down.</field>
      <field type="float" name="tilt" units="rad">Tilt of the drone relative to the deck at contact.</field>
      <field type="float" name="descent_time" units="s">Time from hovering over the target to touchdown (the cost's T), NaN if unknown.</field>
    </message>
  </messages>
</mavlink>
