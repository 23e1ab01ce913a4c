<?xml version="1.0"?>
<!--
  Iris-class quadrotor for D3ARC (paper: 1.816 kg, 4 rotors of 100 mm radius).
  Geometry and inertia follow PX4's Gazebo Iris. The rotors are not JSBSim engines: flight_sim's
  motor model computes each rotor's thrust (lbf, whatever a unit attribute says) and the net rotor
  yaw torque, and writes them to the external_reactions below every step.
  Structural frame: inches, x aft, y right, z up, origin at the centre of gravity.
-->
<fdm_config name="d3arc_quad" version="2.0" release="BETA">
  <fileheader>
    <author>D3ARC flight_sim</author>
    <description>Iris-class quadrotor driven by external rotor forces</description>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.05 </wingarea>
    <wingspan unit="M"> 0.55 </wingspan>
    <chord unit="M"> 0.1 </chord>
    <location name="AERORP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="VRP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance>
    <ixx unit="KG*M2"> 0.029125 </ixx>
    <iyy unit="KG*M2"> 0.029125 </iyy>
    <izz unit="KG*M2"> 0.055225 </izz>
    <emptywt unit="KG"> 1.816 </emptywt>
    <location name="CG" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <!-- Four skid feet 12 cm below the CG; springs sized for ~5 mm static deflection. -->
  <ground_reactions>
    <contact type="BOGEY" name="FOOT_FR">
      <location unit="M"> <x> -0.12 </x> <y> 0.12 </y> <z> -0.12 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.6 </dynamic_friction>
      <rolling_friction> 0.6 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 60 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 3 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="FOOT_FL">
      <location unit="M"> <x> -0.12 </x> <y> -0.12 </y> <z> -0.12 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.6 </dynamic_friction>
      <rolling_friction> 0.6 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 60 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 3 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="FOOT_RR">
      <location unit="M"> <x> 0.12 </x> <y> 0.12 </y> <z> -0.12 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.6 </dynamic_friction>
      <rolling_friction> 0.6 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 60 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 3 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="FOOT_RL">
      <location unit="M"> <x> 0.12 </x> <y> -0.12 </y> <z> -0.12 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.6 </dynamic_friction>
      <rolling_friction> 0.6 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 60 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 3 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
  </ground_reactions>

  <!-- PX4 quad-X numbering: 1 front-right (CCW), 2 rear-left (CCW), 3 front-left (CW), 4 rear-right (CW).
       Thrust points up the body (-z body); rotor_yaw carries the summed reaction torque about +z body. -->
  <external_reactions>
    <force name="rotor1" frame="BODY">
      <location unit="M"> <x> -0.13 </x> <y> 0.22 </y> <z> 0 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="rotor2" frame="BODY">
      <location unit="M"> <x> 0.13 </x> <y> -0.20 </y> <z> 0 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="rotor3" frame="BODY">
      <location unit="M"> <x> -0.13 </x> <y> -0.22 </y> <z> 0 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="rotor4" frame="BODY">
      <location unit="M"> <x> 0.13 </x> <y> 0.20 </y> <z> 0 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <moment name="rotor_yaw" frame="BODY">
      <direction> <x> 0 </x> <y> 0 </y> <z> 1 </z> </direction>
    </moment>
  </external_reactions>

  <!-- Body drag: quadratic (frame and props, Cd*S = 0.05 m2) plus the linear rotor drag
       (0.3 N per m/s) that dominates at multirotor speeds; angular damping keeps a tumbling,
       motor-stopped airframe from spinning up without bound. -->
  <aerodynamics>
    <axis name="DRAG">
      <function name="aero/force/drag_body">
        <description>Body drag</description>
        <sum>
          <product>
            <property>aero/qbar-psf</property>
            <property>metrics/Sw-sqft</property>
            <value> 1.0 </value>
          </product>
          <product>
            <property>velocities/vt-fps</property>
            <value> 0.02055 </value>
          </product>
        </sum>
      </function>
    </axis>
    <axis name="ROLL">
      <function name="aero/moment/roll_damping">
        <product> <property>velocities/p-rad_sec</property> <value> -0.004 </value> </product>
      </function>
    </axis>
    <axis name="PITCH">
      <function name="aero/moment/pitch_damping">
        <product> <property>velocities/q-rad_sec</property> <value> -0.004 </value> </product>
      </function>
    </axis>
    <axis name="YAW">
      <function name="aero/moment/yaw_damping">
        <product> <property>velocities/r-rad_sec</property> <value> -0.004 </value> </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
