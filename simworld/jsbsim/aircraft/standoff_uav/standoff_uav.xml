<?xml version="1.0"?>
<!--
  standoff_uav: a small fixed-wing UAV for the standoff world ([vehicle] model = "jsbsim").

  Airframe: the Aerosonde's geometry and aerodynamic coefficients as published in
  R. W. Beard and T. W. McLain, "Small Unmanned Aircraft: Theory and Practice",
  Princeton University Press, 2012, Appendix E (Table E.2), with its chapter-4 models:
  lift blended to a flat plate past stall (eq. 4.9, M = 50, alpha0 = 0.4712 rad),
  drag as a parasitic term plus induced drag (eq. 4.11), and the motor/propeller
  thrust T = rho S_prop C_prop ((k_motor dt)^2 - Va^2) / 2 (eq. 4.18).
  Changed from the book, so the airframe flies the paper's Table 3 envelope (7-23 m/s):
  mass 2.0 kg (the book's 13.5 kg Aerosonde cruises at 35 m/s), inertias scaled with the
  mass (same geometry), k_motor 30 m/s (the book's 80 is for the heavier aircraft).
  Trim (simworld.jsbsim_fleet.trim at the scenarios' 588 m): 7 m/s alpha 15.3 deg, elevator -14.3 deg,
  throttle 0.20; 15 m/s alpha -0.35 deg, elevator -2.4 deg, throttle 0.53; 23 m/s alpha -2.7 deg, throttle 0.81.

  Inner loops (JSBSim flight-control components; the world sets the ap/*-cmd properties
  from the agent's airspeed and heading-rate commands every guidance tick):
    airspeed -> throttle (PI);
    heading rate -> coordinated-turn bank angle atan(psidot V / g) plus a PI on the
    heading-rate error, limited to the airframe's turn rate and to 35 deg of bank;
    bank -> aileron (P on bank, D on roll rate), surfaces rate-limited;
    altitude -> pitch (PI) -> elevator (P on pitch, D on pitch rate);
    sideslip -> rudder (PI): turn coordination.
  Gains: successive loop closure (Beard and McLain ch. 6) at 15 m/s, then checked in
  tests/test_jsbsim.py. Sign conventions: JSBSim's (heading clockwise from north,
  roll right wing down, elevator trailing edge down positive).
-->
<fdm_config name="standoff_uav" version="2.0" release="ALPHA">
  <fileheader>
    <author>standoff</author>
    <description>Aerosonde-class small fixed-wing UAV with a built-in inner-loop autopilot</description>
    <reference refID="Beard2012" author="R. W. Beard, T. W. McLain"
               title="Small Unmanned Aircraft: Theory and Practice, Appendix E" date="2012"/>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.55 </wingarea>
    <wingspan unit="M"> 2.8956 </wingspan>
    <chord unit="M"> 0.18994 </chord>
    <htailarea unit="M2"> 0 </htailarea>
    <htailarm unit="M"> 0 </htailarm>
    <vtailarea unit="M2"> 0 </vtailarea>
    <vtailarm unit="M"> 0 </vtailarm>
    <location name="AERORP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="VRP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance>
    <!-- the book's inertias x 2.0 / 13.5; ixz as the book's J_xz (integral of x z dm) -->
    <ixx unit="KG*M2"> 0.12213 </ixx>
    <iyy unit="KG*M2"> 0.16815 </iyy>
    <izz unit="KG*M2"> 0.26059 </izz>
    <ixz unit="KG*M2"> 0.017837 </ixz>
    <emptywt unit="KG"> 2.0 </emptywt>
    <location name="CG" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <ground_reactions>
    <!-- one skid, never used: the UAV flies from the first to the last tick -->
    <contact type="STRUCTURE" name="BELLY">
      <location unit="M"> <x> 0 </x> <y> 0 </y> <z> -0.1 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion/>

  <external_reactions>
    <!-- Beard and McLain eq. 4.18 in JSBSim units: S_prop 0.2027 m2 = 2.1819 ft2, k_motor 30 m/s = 98.425 ft/s -->
    <force name="thrust" frame="BODY">
      <function>
        <product>
          <value> 0.5 </value>
          <property> atmosphere/rho-slugs_ft3 </property>
          <value> 2.1819 </value>
          <difference>
            <pow> <product> <value> 98.425 </value> <property> ap/throttle-pos-norm </property> </product> <value> 2 </value> </pow>
            <pow> <property> velocities/vt-fps </property> <value> 2 </value> </pow>
          </difference>
        </product>
      </function>
      <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
      <direction> <x> 1 </x> <y> 0 </y> <z> 0 </z> </direction>
    </force>
  </external_reactions>

  <flight_control name="standoff inner loops">
    <property value="15.0"> ap/airspeed-cmd-mps </property>
    <property value="0.0"> ap/heading-rate-cmd-rps </property>
    <property value="0.0872665"> ap/heading-rate-max-rps </property>
    <property value="100.0"> ap/altitude-cmd-m </property>
    <property value="0.0"> ap/elevator-trim-rad </property>
    <property value="0.0"> ap/throttle-trim-norm </property>
    <property value="2.0"> ap/accel-max-mps2 </property>

    <channel name="airspeed">
      <actuator name="ap/airspeed-cmd-limited-mps">
        <!-- the airframe's |dV/dt| limit: the command moves no faster than a_max -->
        <input> ap/airspeed-cmd-mps </input>
        <rate_limit> ap/accel-max-mps2 </rate_limit>
      </actuator>
      <fcs_function name="ap/airspeed-error-mps">
        <function>
          <difference>
            <property> ap/airspeed-cmd-limited-mps </property>
            <product> <property> velocities/vt-fps </property> <value> 0.3048 </value> </product>
          </difference>
        </function>
      </fcs_function>
      <pid name="ap/throttle-pi">
        <input> ap/airspeed-error-mps </input>
        <kp> 0.08 </kp>
        <ki> 0.02 </ki>
        <kd> 0.0 </kd>
        <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
      </pid>
      <summer name="ap/throttle-sum">
        <!-- an electric motor follows its command within a few steps: no actuator model -->
        <input> ap/throttle-pi </input>
        <input> ap/throttle-trim-norm </input>
        <clipto> <min> 0.0 </min> <max> 1.0 </max> </clipto>
        <output> ap/throttle-pos-norm </output>
      </summer>
    </channel>

    <channel name="turn">
      <fcs_function name="ap/heading-rate-cmd-limited-rps">
        <function>
          <max>
            <product> <value> -1.0 </value> <property> ap/heading-rate-max-rps </property> </product>
            <min> <property> ap/heading-rate-cmd-rps </property> <property> ap/heading-rate-max-rps </property> </min>
          </max>
        </function>
      </fcs_function>
      <fcs_function name="ap/bank-ff-rad">
        <!-- coordinated turn: tan(phi) = psidot V / g (V in ft/s, g = 32.174 ft/s2) -->
        <function>
          <atan>
            <quotient>
              <product> <property> ap/heading-rate-cmd-limited-rps </property> <property> velocities/vt-fps </property> </product>
              <value> 32.174 </value>
            </quotient>
          </atan>
        </function>
      </fcs_function>
      <lag_filter name="ap/heading-rate-filtered-rps">
        <!-- the heading rate seen through a 0.5 s lag: the yaw oscillation (aileron yaw, C_n_da) stays out of the loop -->
        <input> velocities/psidot-rad_sec </input>
        <c1> 2.0 </c1>
      </lag_filter>
      <summer name="ap/heading-rate-error-rps">
        <input> ap/heading-rate-cmd-limited-rps </input>
        <input> -ap/heading-rate-filtered-rps </input>
      </summer>
      <pid name="ap/bank-pi-rad">
        <input> ap/heading-rate-error-rps </input>
        <kp> 0.3 </kp>
        <ki> 1.0 </ki>
        <kd> 0.0 </kd>
        <clipto> <min> -0.3 </min> <max> 0.3 </max> </clipto>
      </pid>
      <summer name="ap/bank-cmd-rad">
        <input> ap/bank-ff-rad </input>
        <input> ap/bank-pi-rad </input>
        <clipto> <min> -0.6109 </min> <max> 0.6109 </max> </clipto>
      </summer>
      <fcs_function name="ap/aileron-cmd-rad">
        <function>
          <difference>
            <product> <value> 1.33 </value> <difference> <property> ap/bank-cmd-rad </property> <property> attitude/phi-rad </property> </difference> </product>
            <product> <value> 0.05 </value> <property> velocities/p-rad_sec </property> </product>
          </difference>
        </function>
      </fcs_function>
      <actuator name="fcs/aileron-actuator">
        <input> ap/aileron-cmd-rad </input>
        <rate_limit> 3.0 </rate_limit>
        <clipto> <min> -0.349 </min> <max> 0.349 </max> </clipto>
        <output> fcs/aileron-pos-rad </output>
      </actuator>
      <pid name="ap/rudder-pi-rad">
        <input> -aero/beta-rad </input>
        <kp> 1.0 </kp>
        <ki> 0.5 </ki>
        <kd> 0.0 </kd>
        <clipto> <min> -0.349 </min> <max> 0.349 </max> </clipto>
      </pid>
      <actuator name="fcs/rudder-actuator">
        <input> ap/rudder-pi-rad </input>
        <rate_limit> 3.0 </rate_limit>
        <clipto> <min> -0.349 </min> <max> 0.349 </max> </clipto>
        <output> fcs/rudder-pos-rad </output>
      </actuator>
    </channel>

    <channel name="pitch">
      <fcs_function name="ap/altitude-error-m">
        <function>
          <difference>
            <property> ap/altitude-cmd-m </property>
            <product> <property> position/h-sl-ft </property> <value> 0.3048 </value> </product>
          </difference>
        </function>
      </fcs_function>
      <pid name="ap/pitch-cmd-rad">
        <input> ap/altitude-error-m </input>
        <kp> 0.03 </kp>
        <ki> 0.005 </ki>
        <kd> 0.0 </kd>
        <clipto> <min> -0.26 </min> <max> 0.26 </max> </clipto>
      </pid>
      <fcs_function name="ap/elevator-cmd-rad">
        <function>
          <sum>
            <property> ap/elevator-trim-rad </property>
            <product> <value> -2.0 </value> <difference> <property> ap/pitch-cmd-rad </property> <property> attitude/theta-rad </property> </difference> </product>
            <product> <value> 0.46 </value> <property> velocities/q-rad_sec </property> </product>
          </sum>
        </function>
      </fcs_function>
      <actuator name="fcs/elevator-actuator">
        <input> ap/elevator-cmd-rad </input>
        <rate_limit> 3.0 </rate_limit>
        <clipto> <min> -0.436 </min> <max> 0.436 </max> </clipto>
        <output> fcs/elevator-pos-rad </output>
      </actuator>
    </channel>
  </flight_control>

  <aerodynamics>
    <axis name="LIFT">
      <function name="aero/force/lift">
        <description>Lift: C_L(alpha) (eq. 4.9, tabulated) + C_L_de de</description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <sum>
            <table>
              <independentVar lookup="row"> aero/alpha-rad </independentVar>
              <tableData>
                -0.5236 -0.5072
                -0.4887 -0.6884
                -0.4538 -1.0081
                -0.4189 -1.1064
                -0.3840 -1.0348
                -0.3491 -0.9227
                -0.3142 -0.8036
                 0.0000  0.2800
                 0.3491  1.4815
                 0.3840  1.5878
                 0.4189  1.6282
                 0.4538  1.4029
                 0.4887  0.8532
                 0.5236  0.5452
                 1.5708  0.0000
              </tableData>
            </table>
            <product> <value> -0.36 </value> <property> fcs/elevator-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>
    <axis name="DRAG">
      <function name="aero/force/drag">
        <description>Drag: C_D_p + (C_L0 + C_La alpha)^2 / (pi e AR), e = 0.9, AR = b^2/S = 15.245</description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <sum>
            <value> 0.0437 </value>
            <quotient>
              <pow> <sum> <value> 0.28 </value> <product> <value> 3.45 </value> <property> aero/alpha-rad </property> </product> </sum> <value> 2 </value> </pow>
              <value> 43.103 </value>
            </quotient>
          </sum>
        </product>
      </function>
    </axis>
    <axis name="SIDE">
      <function name="aero/force/side">
        <description>Side force: C_Y_beta beta + C_Y_dr dr</description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <sum>
            <product> <value> -0.98 </value> <property> aero/beta-rad </property> </product>
            <product> <value> -0.17 </value> <property> fcs/rudder-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>
    <axis name="ROLL">
      <function name="aero/moment/roll">
        <description>Roll: C_l_beta beta + (C_l_p p + C_l_r r) b/2V + C_l_da da + C_l_dr dr</description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <sum>
            <product> <value> -0.12 </value> <property> aero/beta-rad </property> </product>
            <product> <value> -0.26 </value> <property> aero/bi2vel </property> <property> velocities/p-aero-rad_sec </property> </product>
            <product> <value> 0.14 </value> <property> aero/bi2vel </property> <property> velocities/r-aero-rad_sec </property> </product>
            <product> <value> 0.08 </value> <property> fcs/aileron-pos-rad </property> </product>
            <product> <value> 0.105 </value> <property> fcs/rudder-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>
    <axis name="PITCH">
      <function name="aero/moment/pitch">
        <description>Pitch: C_m0 + C_m_alpha alpha + C_m_q q c/2V + C_m_de de</description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <sum>
            <value> -0.02338 </value>
            <product> <value> -0.38 </value> <property> aero/alpha-rad </property> </product>
            <product> <value> -3.6 </value> <property> aero/ci2vel </property> <property> velocities/q-aero-rad_sec </property> </product>
            <product> <value> -0.5 </value> <property> fcs/elevator-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>
    <axis name="YAW">
      <function name="aero/moment/yaw">
        <description>Yaw: C_n_beta beta + (C_n_p p + C_n_r r) b/2V + C_n_da da + C_n_dr dr</description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <sum>
            <product> <value> 0.25 </value> <property> aero/beta-rad </property> </product>
            <product> <value> 0.022 </value> <property> aero/bi2vel </property> <property> velocities/p-aero-rad_sec </property> </product>
            <product> <value> -0.35 </value> <property> aero/bi2vel </property> <property> velocities/r-aero-rad_sec </property> </product>
            <product> <value> 0.06 </value> <property> fcs/aileron-pos-rad </property> </product>
            <product> <value> -0.032 </value> <property> fcs/rudder-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
