<?xml version='1.0' encoding='UTF-8'?>
<!-- PlotJuggler layout for the annotated MCAP that pvreplay run writes with its mcap-out option:
     File > Load layout,
     then open the .mcap (DataLoad MCAP). Curves are fields of /pvreplay/state
     (pvreplay_msgs/msg/FrameState, one field per frames.csv column: docs/outputs.md). -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="pvreplay" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.25;0.25;0.25;0.25" count="4">
     <DockArea name="image errors">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/pvreplay/state/err_r" color="#1f77b4"/>
       <curve name="/pvreplay/state/err_theta" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="forward velocity">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/pvreplay/state/nu_c_vx" color="#1ac938"/>
       <curve name="/pvreplay/state/nu_ref_u" color="#ff7f0e"/>
       <curve name="/pvreplay/state/u" color="#9467bd"/>
       <curve name="/pvreplay/state/err_vx" color="#17becf"/>
      </plot>
     </DockArea>
     <DockArea name="height and yaw rate">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/pvreplay/state/eta_z" color="#1f77b4"/>
       <curve name="/pvreplay/state/depth_m" color="#bcbd22"/>
       <curve name="/pvreplay/state/nu_ref_r" color="#f14cc1"/>
      </plot>
     </DockArea>
     <DockArea name="stage times [ms]">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/pvreplay/state/t_extract_ms" color="#1f77b4"/>
       <curve name="/pvreplay/state/t_kalman_ms" color="#d62728"/>
       <curve name="/pvreplay/state/t_servo_ms" color="#1ac938"/>
       <curve name="/pvreplay/state/t_nmpc_ms" color="#ff7f0e"/>
       <curve name="/pvreplay/state/t_total_ms" color="#9467bd"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad MCAP"/>
 </Plugins>
 <previouslyLoaded_Datafiles/>
 <customMathEquations/>
 <snippets/>
</root>
