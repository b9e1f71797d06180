<!-- trocar in the paper's node layout: perception-and-mapping → planner (DTR, DS) → the dVRK arm over
     its CRTK topics. With simulate:=true (the default) the arm is trocar_sim_psm_node and the stereo
     endoscope trocar_sim_endoscope_node on the built-in bladder-pushing scenario; with
     simulate:=false the endoscope's image topics (left, right, their camera_info beside them) and
     a dVRK console under `ns` must be up.
       roslaunch trocar trocar.launch [task:=FILE] [out:=DIR] [record:=BAG] [rviz:=true] [verb:=servo_cp]
     The planner is required: when its task ends (Depart, or a safety state), the launch ends. -->
<launch>
  <arg name="ns" default="/PSM2"/>
  <arg name="simulate" default="true"/>
  <arg name="left" default="/endoscope/left/image_raw"/>
  <arg name="right" default="/endoscope/right/image_raw"/>
  <arg name="out" default="trocar_run"/>        <!-- the planner's outputs (relative: to ROS_HOME) -->
  <arg name="truth" default=""/>                <!-- simulate: the true clearances' summary (JSON) -->
  <arg name="record" default=""/>               <!-- a bag of the stereo pairs perception saw -->
  <arg name="rviz" default="false"/>
  <!-- the CRTK verb of the 20 Hz set-point stream: interpolate_cp (the arm interpolates between
       set-points, CRTK's verb for a stream below its servo rate) or servo_cp (docs/ros.md) -->
  <arg name="verb" default="interpolate_cp"/>
  <!-- a task file (docs/control.md); empty: the built-in scenario's task -->
  <arg name="task" default=""/>
  <!-- true: the planner serves tasks on the /trocar/task action instead of running `task` once -->
  <arg name="action" default="false"/>

  <node if="$(arg simulate)" pkg="trocar" type="trocar_sim_psm_node" name="trocar_sim_psm">
    <param name="ns" value="$(arg ns)"/>
  </node>
  <node if="$(arg simulate)" pkg="trocar" type="trocar_sim_endoscope_node" name="trocar_sim_endoscope">
    <param name="ns" value="$(arg ns)"/>
    <param name="out" value="$(arg truth)"/>
  </node>
  <node pkg="trocar" type="trocar_perception_node" name="trocar_perception">
    <param name="ns" value="$(arg ns)"/>
    <param name="left" value="$(arg left)"/>
    <param name="right" value="$(arg right)"/>
    <param name="record" value="$(arg record)"/>
  </node>
  <node pkg="trocar" type="trocar_planner_node" name="trocar_planner" required="true" output="screen">
    <param name="ns" value="$(arg ns)"/>
    <param name="world" value="topics"/>
    <param name="verb" value="$(arg verb)"/>
    <param name="task" value="$(arg task)"/>
    <param name="action" value="$(arg action)"/>
    <param name="out" value="$(arg out)"/>
  </node>
  <node if="$(arg rviz)" pkg="rviz" type="rviz" name="rviz" args="-d $(find trocar)/rviz/trocar.rviz"/>
</launch>
