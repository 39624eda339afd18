<?xml version="1.0"?>
<mavlink>
  <!--
    stt-offboard dialect: common.xml plus the two messages the companion uses for obstacles.

    Message ids:
      59200 STT_OBSTACLE: our own. Unused by every dialect pymavlink ships (common 0-12920,
            ardupilotmega 11000-11999, ASLUAV 8000-8999, uAvionix 10001-10999, loweheiser
            10150-10199, icarous 42000-42999, python_array_test/test 17000-17158, cubepilot
            50000-50099, csAirLink 52000-52099, storm32 60000-60049, AVSSUAS 60050-60099).
            all.xml allocates the next public range upward from 52100, so 59200 sits at the far
            end of the free gap below storm32. tests/link/test_dialect.py re-checks this against
            the installed pymavlink.
      11037 OBSTACLE_DISTANCE_3D: copied field-for-field (names, types, order) from
            ardupilotmega.xml so CRC_EXTRA and the wire format match ArduPilot and any peer built
            from ardupilotmega/all.xml. Including ardupilotmega.xml instead would pull in five more
            dialects for one message. A test compares CRC_EXTRA with pymavlink's ardupilotmega.
  -->
  <include>common.xml</include>
  <version>3</version>
  <dialect>0</dialect>
  <enums>
    <enum name="STT_OBSTACLE_ACTION">
      <description>What a STT_OBSTACLE message does to the receiver's obstacle table.</description>
      <entry value="0" name="STT_OBSTACLE_ACTION_ADD">
        <description>A new obstacle (an existing one with the same id is replaced).</description>
      </entry>
      <entry value="1" name="STT_OBSTACLE_ACTION_UPDATE">
        <description>New state of a known obstacle (treated as ADD if the id is unknown).</description>
      </entry>
      <entry value="2" name="STT_OBSTACLE_ACTION_REMOVE">
        <description>The obstacle is gone; state fields are ignored.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="59200" name="STT_OBSTACLE">
      <description>A moving ball obstacle B(o(t), r(t)): centre position and velocity, radius and its rate. Sent by a perception or mission component at the rate it tracks the obstacle.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp of the estimate (sender's time since boot or UNIX epoch).</field>
      <field type="float" name="x" units="m">Centre X position in frame.</field>
      <field type="float" name="y" units="m">Centre Y position in frame.</field>
      <field type="float" name="z" units="m">Centre Z position in frame.</field>
      <field type="float" name="vx" units="m/s">Centre X velocity in frame.</field>
      <field type="float" name="vy" units="m/s">Centre Y velocity in frame.</field>
      <field type="float" name="vz" units="m/s">Centre Z velocity in frame.</field>
      <field type="float" name="radius" units="m">Ball radius (not inflated by the vehicle size).</field>
      <field type="float" name="radius_rate" units="m/s">Rate of change of the radius.</field>
      <field type="float" name="position_std" units="m">Standard deviation of the centre position; NaN if unknown.</field>
      <field type="uint16_t" name="obstacle_id" instance="true">Id of the obstacle, unique per sender.</field>
      <field type="uint8_t" name="frame" enum="MAV_FRAME">Frame of position and velocity; MAV_FRAME_LOCAL_NED is the only one the companion accepts.</field>
      <field type="uint8_t" name="action" enum="STT_OBSTACLE_ACTION">Add, update or remove.</field>
    </message>
    <message id="11037" name="OBSTACLE_DISTANCE_3D">
      <description>Obstacle located as a 3D vector (copied verbatim from ardupilotmega.xml; keep in sync).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="uint8_t" name="sensor_type" enum="MAV_DISTANCE_SENSOR">Class id of the distance sensor type.</field>
      <field type="uint8_t" name="frame" enum="MAV_FRAME">Coordinate frame of reference.</field>
      <field type="uint16_t" name="obstacle_id" instance="true"> Unique ID given to each obstacle so that its movement can be tracked. Use UINT16_MAX if object ID is unknown or cannot be determined.</field>
      <field type="float" name="x" units="m"> X position of the obstacle.</field>
      <field type="float" name="y" units="m"> Y position of the obstacle.</field>
      <field type="float" name="z" units="m"> Z position of the obstacle.</field>
      <field type="float" name="min_distance" units="m">Minimum distance the sensor can measure.</field>
      <field type="float" name="max_distance" units="m">Maximum distance the sensor can measure.</field>
    </message>
  </messages>
</mavlink>
