<routes>
    <vType id="human" vClass="passenger" carFollowModel="IDM" accel="1.1" decel="1.5" emergencyDecel="10000.0" apparentDecel="1.5" tau="1.2" minGap="2.0" delta="4.0" stepping="0.25" length="2.0" maxSpeed="33.33" speedFactor="1" speedDev="0" sigma="0" collisionMinGapFactor="0" emissionClass="HBEFA4/PC_petrol_Euro-4" color="0.6,0.6,0.6"/>
    <route id="r0" edges="e0 e1" repeat="410"/>
    <route id="r1" edges="e1 e0" repeat="410"/>
    <vehicle id="veh000" type="human" route="r1" depart="0" departLane="0" departPos="437.2542633448537" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh001" type="human" route="r1" depart="0" departLane="0" departPos="414.8309677887074" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh002" type="human" route="r1" depart="0" departLane="0" departPos="392.407672232561" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh003" type="human" route="r1" depart="0" departLane="0" departPos="369.9843766764146" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh004" type="human" route="r1" depart="0" departLane="0" departPos="347.56108112026834" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh005" type="human" route="r1" depart="0" departLane="0" departPos="325.13778556412205" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh006" type="human" route="r1" depart="0" departLane="0" departPos="302.71449000797566" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh007" type="human" route="r1" depart="0" departLane="0" departPos="280.29119445182926" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh008" type="human" route="r1" depart="0" departLane="0" departPos="257.86789889568297" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh009" type="human" route="r1" depart="0" departLane="0" departPos="235.44460333953668" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh010" type="human" route="r1" depart="0" departLane="0" departPos="213.02130778339028" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh011" type="human" route="r1" depart="0" departLane="0" departPos="190.59801222724388" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh012" type="human" route="r1" depart="0" departLane="0" departPos="168.1747166710976" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh013" type="human" route="r1" depart="0" departLane="0" departPos="145.7514211149513" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh014" type="human" route="r1" depart="0" departLane="0" departPos="123.32812555880491" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh015" type="human" route="r1" depart="0" departLane="0" departPos="100.90483000265851" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh016" type="human" route="r1" depart="0" departLane="0" departPos="78.48153444651223" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh017" type="human" route="r1" depart="0" departLane="0" departPos="56.05823889036594" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh018" type="human" route="r1" depart="0" departLane="0" departPos="33.63494333421954" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh019" type="human" route="r1" depart="0" departLane="0" departPos="11.2116477780732" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh020" type="human" route="r0" depart="0" departLane="0" departPos="448.46591112292685" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh021" type="human" route="r0" depart="0" departLane="0" departPos="426.0426155667805" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh022" type="human" route="r0" depart="0" departLane="0" departPos="403.61932001063417" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh023" type="human" route="r0" depart="0" departLane="0" departPos="381.1960244544878" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh024" type="human" route="r0" depart="0" departLane="0" departPos="358.7727288983415" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh025" type="human" route="r0" depart="0" departLane="0" departPos="336.34943334219514" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh026" type="human" route="r0" depart="0" departLane="0" departPos="313.9261377860488" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh027" type="human" route="r0" depart="0" departLane="0" departPos="291.50284222990246" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh028" type="human" route="r0" depart="0" departLane="0" departPos="269.0795466737561" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh029" type="human" route="r0" depart="0" departLane="0" departPos="246.65625111760977" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh030" type="human" route="r0" depart="0" departLane="0" departPos="224.23295556146343" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh031" type="human" route="r0" depart="0" departLane="0" departPos="201.80966000531708" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh032" type="human" route="r0" depart="0" departLane="0" departPos="179.38636444917074" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh033" type="human" route="r0" depart="0" departLane="0" departPos="156.9630688930244" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh034" type="human" route="r0" depart="0" departLane="0" departPos="134.53977333687806" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh035" type="human" route="r0" depart="0" departLane="0" departPos="112.11647778073171" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh036" type="human" route="r0" depart="0" departLane="0" departPos="89.69318222458537" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh037" type="human" route="r0" depart="0" departLane="0" departPos="67.26988666843903" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh038" type="human" route="r0" depart="0" departLane="0" departPos="44.846591112292685" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh039" type="human" route="r0" depart="0" departLane="0" departPos="22.423295556146343" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh040" type="human" route="r0" depart="0" departLane="0" departPos="1.0" departSpeed="16.0" insertionChecks="none"/>
</routes>
