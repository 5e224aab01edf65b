<!DOCTYPE PickedPoints>
<PickedPoints>
 <DocumentData>
  <DataFileName name="obj_000001.ply"/>
  <templateName name=""/>
 </DocumentData>
 <point x="-18.585956" y="-1.114287" z="142.366317" name="kp00" active="1"/>
 <point x="6.125208" y="8.965943" z="-102.472036" name="kp01" active="1"/>
 <point x="51.250000" y="-3.320410" z="27.056449" name="kp02" active="1"/>
 <point x="-40.530937" y="-3.796102" z="-14.287643" name="kp03" active="1"/>
 <point x="-20.324284" y="32.445145" z="62.194916" name="kp04" active="1"/>
 <point x="9.156597" y="-33.200764" z="81.157486" name="kp05" active="1"/>
 <point x="25.883480" y="-18.873913" z="-39.153018" name="kp06" active="1"/>
 <point x="-53.472900" y="-2.160159" z="-77.456376" name="kp07" active="1"/>
 <point x="10.054285" y="32.794027" z="-5.754565" name="kp08" active="1"/>
 <point x="0.666072" y="-35.573616" z="16.898713" name="kp09" active="1"/>
 <point x="21.435062" y="20.082985" z="104.077911" name="kp10" active="1"/>
 <point x="-12.836755" y="35.060296" z="-57.031776" name="kp11" active="1"/>
 <point x="-36.292026" y="-17.316925" z="52.298788" name="kp12" active="1"/>
 <point x="-16.277407" y="-34.102957" z="-63.636361" name="kp13" active="1"/>
 <point x="-37.681383" y="2.096025" z="97.216629" name="kp14" active="1"/>
 <point x="24.258355" y="21.290739" z="56.980837" name="kp15" active="1"/>
 <point x="-28.726662" y="26.841249" z="17.787832" name="kp16" active="1"/>
 <point x="47.461084" y="11.000000" z="-14.831204" name="kp17" active="1"/>
 <point x="27.415522" y="16.150446" z="-65.371086" name="kp18" active="1"/>
 <point x="-15.434234" y="-34.358731" z="-22.822951" name="kp19" active="1"/>
</PickedPoints>
