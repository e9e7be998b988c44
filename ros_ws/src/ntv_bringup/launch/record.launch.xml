<!-- Record one vehicle's topics into a bag (MCAP by default):
       ros2 launch ntv_bringup record.launch.xml out:=run1 vehicle:=/car1
     The recorder is ntv_bag's bag_recorder (what `ntv record` runs). The bag keeps the
     graph's names (/car1/ntv/...): read it back with the ntv verbs' remap option
     (/car1/ntv/imu/chassis:=/ntv/imu/chassis, ...). -->
<launch>
  <arg name="out" description="bag directory to write"/>
  <arg name="vehicle" default="" description="the vehicle's namespace with its leading / ('': the contract's names)"/>
  <arg name="storage" default="mcap" description="mcap or sqlite3"/>
  <node pkg="ntv_bag" exec="bag_recorder" output="screen"
        args="--out $(var out) --storage $(var storage) --topics $(var vehicle)/ntv/imu/chassis $(var vehicle)/ntv/imu/body $(var vehicle)/ntv/tilt/potentiometer $(var vehicle)/ntv/steering $(var vehicle)/ntv/odom $(var vehicle)/ntv/sim/truth $(var vehicle)/ntv/ground_forces $(var vehicle)/ntv/tilt/command /diagnostics"/>
</launch>
