<routes>
    <vType id="human" vClass="passenger" carFollowModel="IDM" accel="0.8" decel="1.5" emergencyDecel="10000.0" apparentDecel="1.5" tau="1.2" minGap="2.0" delta="4.0" stepping="0.25" length="2.0" maxSpeed="33.33" speedFactor="1" speedDev="0" sigma="0" collisionMinGapFactor="0" emissionClass="HBEFA4/PC_petrol_Euro-4" color="0.6,0.6,0.6"/>
    <route id="r0" edges="e0"/>
    <vehicle id="veh000" type="human" route="r0" depart="0" departLane="0" departPos="896.9318222461924" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh001" type="human" route="r0" depart="0" departLane="0" departPos="874.5085266900376" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh002" type="human" route="r0" depart="0" departLane="0" departPos="852.0852311338828" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh003" type="human" route="r0" depart="0" departLane="0" departPos="829.661935577728" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh004" type="human" route="r0" depart="0" departLane="0" departPos="807.2386400215731" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh005" type="human" route="r0" depart="0" departLane="0" departPos="784.8153444654183" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh006" type="human" route="r0" depart="0" departLane="0" departPos="762.3920489092635" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh007" type="human" route="r0" depart="0" departLane="0" departPos="739.9687533531087" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh008" type="human" route="r0" depart="0" departLane="0" departPos="717.5454577969539" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh009" type="human" route="r0" depart="0" departLane="0" departPos="695.1221622407991" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh010" type="human" route="r0" depart="0" departLane="0" departPos="672.6988666846443" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh011" type="human" route="r0" depart="0" departLane="0" departPos="650.2755711284894" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh012" type="human" route="r0" depart="0" departLane="0" departPos="627.8522755723346" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh013" type="human" route="r0" depart="0" departLane="0" departPos="605.4289800161798" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh014" type="human" route="r0" depart="0" departLane="0" departPos="583.005684460025" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh015" type="human" route="r0" depart="0" departLane="0" departPos="560.5823889038702" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh016" type="human" route="r0" depart="0" departLane="0" departPos="538.1590933477154" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh017" type="human" route="r0" depart="0" departLane="0" departPos="515.7357977915606" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh018" type="human" route="r0" depart="0" departLane="0" departPos="493.3125022354058" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh019" type="human" route="r0" depart="0" departLane="0" departPos="470.889206679251" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh020" type="human" route="r0" depart="0" departLane="0" departPos="448.4659111230962" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh021" type="human" route="r0" depart="0" departLane="0" departPos="426.0426155669414" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh022" type="human" route="r0" depart="0" departLane="0" departPos="403.61932001078657" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh023" type="human" route="r0" depart="0" departLane="0" departPos="381.19602445463175" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh024" type="human" route="r0" depart="0" departLane="0" departPos="358.77272889847694" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh025" type="human" route="r0" depart="0" departLane="0" departPos="336.34943334232213" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh026" type="human" route="r0" depart="0" departLane="0" departPos="313.9261377861673" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh027" type="human" route="r0" depart="0" departLane="0" departPos="291.5028422300125" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh028" type="human" route="r0" depart="0" departLane="0" departPos="269.0795466738577" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh029" type="human" route="r0" depart="0" departLane="0" departPos="246.6562511177029" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh030" type="human" route="r0" depart="0" departLane="0" departPos="224.2329555615481" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh031" type="human" route="r0" depart="0" departLane="0" departPos="201.80966000539328" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh032" type="human" route="r0" depart="0" departLane="0" departPos="179.38636444923847" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh033" type="human" route="r0" depart="0" departLane="0" departPos="156.96306889308366" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh034" type="human" route="r0" depart="0" departLane="0" departPos="134.53977333692885" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh035" type="human" route="r0" depart="0" departLane="0" departPos="112.11647778077405" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh036" type="human" route="r0" depart="0" departLane="0" departPos="89.69318222461924" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh037" type="human" route="r0" depart="0" departLane="0" departPos="67.26988666846442" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh038" type="human" route="r0" depart="0" departLane="0" departPos="44.84659111230962" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh039" type="human" route="r0" depart="0" departLane="0" departPos="22.42329555615481" departSpeed="15.0" insertionChecks="none"/>
    <vehicle id="veh040" type="human" route="r0" depart="0" departLane="0" departPos="0.0" departSpeed="15.0" insertionChecks="none"/>
</routes>
