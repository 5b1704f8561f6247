<?xml version="1.0" encoding="UTF-8"?>

<!-- grid: persons: written by v2x.world.sumo_scenarios from the validated output of
    <randomTrips net-file="grid.net.xml" validate="true" threads="1" seed="199" begin="0" end="1800" pedestrians="true" prefix="ped" period="5.000" min-distance="150" length="true"/>
-->

<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="pedestrian" vClass="pedestrian" length="0.5" width="0.5" height="1.75"/>
    <person id="ped0" depart="0.00" type="pedestrian">
        <walk from="C0C1" to="C1C0"/>
    </person>
    <person id="ped1" depart="5.00" type="pedestrian">
        <walk from="B2A2" to="E0F0"/>
    </person>
    <person id="ped2" depart="10.00" type="pedestrian">
        <walk from="A0A1" to="E0E1"/>
    </person>
    <person id="ped3" depart="15.00" type="pedestrian">
        <walk from="C0C1" to="B1B2"/>
    </person>
    <person id="ped4" depart="20.00" type="pedestrian">
        <walk from="C1B1" to="D0D1"/>
    </person>
    <person id="ped5" depart="25.00" type="pedestrian">
        <walk from="E1E2" to="E0E1"/>
    </person>
    <person id="ped6" depart="30.00" type="pedestrian">
        <walk from="C2D2" to="B1B0"/>
    </person>
    <person id="ped7" depart="35.00" type="pedestrian">
        <walk from="C2D2" to="D1D2"/>
    </person>
    <person id="ped8" depart="40.00" type="pedestrian">
        <walk from="E2F2" to="B2C2"/>
    </person>
    <person id="ped9" depart="45.00" type="pedestrian">
        <walk from="C1B1" to="E1D1"/>
    </person>
    <person id="ped10" depart="50.00" type="pedestrian">
        <walk from="C1C2" to="E1E2"/>
    </person>
    <person id="ped11" depart="55.00" type="pedestrian">
        <walk from="C1B1" to="B0C0"/>
    </person>
    <person id="ped12" depart="60.00" type="pedestrian">
        <walk from="E2D2" to="B2B1"/>
    </person>
    <person id="ped13" depart="65.00" type="pedestrian">
        <walk from="E1F1" to="F2F1"/>
    </person>
    <person id="ped14" depart="70.00" type="pedestrian">
        <walk from="D2D1" to="D0E0.65.00"/>
    </person>
    <person id="ped15" depart="75.00" type="pedestrian">
        <walk from="E2F2" to="F1F0"/>
    </person>
    <person id="ped16" depart="80.00" type="pedestrian">
        <walk from="A1B1" to="D0D1"/>
    </person>
    <person id="ped17" depart="85.00" type="pedestrian">
        <walk from="D1D0" to="F1F2"/>
    </person>
    <person id="ped18" depart="90.00" type="pedestrian">
        <walk from="E1E0.130.00" to="A0A1"/>
    </person>
    <person id="ped19" depart="95.00" type="pedestrian">
        <walk from="E1E2" to="B0B1"/>
    </person>
    <person id="ped20" depart="100.00" type="pedestrian">
        <walk from="E1D1" to="F2F1"/>
    </person>
    <person id="ped21" depart="105.00" type="pedestrian">
        <walk from="A1A0" to="F0E0"/>
    </person>
    <person id="ped22" depart="110.00" type="pedestrian">
        <walk from="F0E0" to="D1D2"/>
    </person>
    <person id="ped23" depart="115.00" type="pedestrian">
        <walk from="E0F0" to="B1B2"/>
    </person>
    <person id="ped24" depart="120.00" type="pedestrian">
        <walk from="D0C0" to="C1B1"/>
    </person>
    <person id="ped25" depart="125.00" type="pedestrian">
        <walk from="C2C1" to="C1D1"/>
    </person>
    <person id="ped26" depart="130.00" type="pedestrian">
        <walk from="F0E0" to="C1D1"/>
    </person>
    <person id="ped27" depart="135.00" type="pedestrian">
        <walk from="D0C0" to="F1F2"/>
    </person>
    <person id="ped28" depart="140.00" type="pedestrian">
        <walk from="F1F2" to="B1B0"/>
    </person>
    <person id="ped29" depart="145.00" type="pedestrian">
        <walk from="C0C1" to="A0B0"/>
    </person>
    <person id="ped30" depart="150.00" type="pedestrian">
        <walk from="F1F2" to="E0E1"/>
    </person>
    <person id="ped31" depart="155.00" type="pedestrian">
        <walk from="B2B1" to="F1F0"/>
    </person>
    <person id="ped32" depart="160.00" type="pedestrian">
        <walk from="B1B0" to="A0A1"/>
    </person>
    <person id="ped33" depart="165.00" type="pedestrian">
        <walk from="C0B0" to="B2B1"/>
    </person>
    <person id="ped34" depart="170.00" type="pedestrian">
        <walk from="B1B0" to="C0C1"/>
    </person>
    <person id="ped35" depart="175.00" type="pedestrian">
        <walk from="C1D1" to="D0D1"/>
    </person>
    <person id="ped36" depart="180.00" type="pedestrian">
        <walk from="A0B0.65.00" to="E0E1"/>
    </person>
    <person id="ped37" depart="185.00" type="pedestrian">
        <walk from="D1D2" to="E0F0"/>
    </person>
    <person id="ped38" depart="190.00" type="pedestrian">
        <walk from="A0B0" to="C0C1"/>
    </person>
    <person id="ped39" depart="195.00" type="pedestrian">
        <walk from="E2D2" to="B2A2"/>
    </person>
    <person id="ped40" depart="200.00" type="pedestrian">
        <walk from="B1B0" to="E2E1"/>
    </person>
    <person id="ped41" depart="205.00" type="pedestrian">
        <walk from="B0C0" to="F2F1"/>
    </person>
    <person id="ped42" depart="210.00" type="pedestrian">
        <walk from="F1F0" to="C0B0"/>
    </person>
    <person id="ped43" depart="215.00" type="pedestrian">
        <walk from="D0D1" to="E1E2"/>
    </person>
    <person id="ped44" depart="220.00" type="pedestrian">
        <walk from="A2B2" to="F0F1"/>
    </person>
    <person id="ped45" depart="225.00" type="pedestrian">
        <walk from="E2F2" to="D0D1"/>
    </person>
    <person id="ped46" depart="230.00" type="pedestrian">
        <walk from="E0D0" to="F2E2"/>
    </person>
    <person id="ped47" depart="235.00" type="pedestrian">
        <walk from="F1F0" to="E0E1"/>
    </person>
    <person id="ped48" depart="240.00" type="pedestrian">
        <walk from="F0E0" to="B2B1"/>
    </person>
    <person id="ped49" depart="245.00" type="pedestrian">
        <walk from="F1F0" to="A2B2"/>
    </person>
    <person id="ped50" depart="250.00" type="pedestrian">
        <walk from="A0A1" to="F2F1"/>
    </person>
    <person id="ped51" depart="255.00" type="pedestrian">
        <walk from="C1C2" to="D0C0"/>
    </person>
    <person id="ped52" depart="260.00" type="pedestrian">
        <walk from="A1B1" to="B2C2"/>
    </person>
    <person id="ped53" depart="265.00" type="pedestrian">
        <walk from="F2F1" to="C0C1"/>
    </person>
    <person id="ped54" depart="270.00" type="pedestrian">
        <walk from="D0E0" to="C1B1"/>
    </person>
    <person id="ped55" depart="275.00" type="pedestrian">
        <walk from="D0D1" to="C2D2"/>
    </person>
    <person id="ped56" depart="280.00" type="pedestrian">
        <walk from="C0D0" to="C2C1"/>
    </person>
    <person id="ped57" depart="285.00" type="pedestrian">
        <walk from="C0C1" to="F1E1"/>
    </person>
    <person id="ped58" depart="290.00" type="pedestrian">
        <walk from="D0D1" to="E1E2"/>
    </person>
    <person id="ped59" depart="295.00" type="pedestrian">
        <walk from="B1B2" to="E1E0"/>
    </person>
    <person id="ped60" depart="300.00" type="pedestrian">
        <walk from="C2B2" to="D1D0"/>
    </person>
    <person id="ped61" depart="305.00" type="pedestrian">
        <walk from="D2D1" to="B1A1"/>
    </person>
    <person id="ped62" depart="310.00" type="pedestrian">
        <walk from="E2F2" to="F0F1"/>
    </person>
    <person id="ped63" depart="315.00" type="pedestrian">
        <walk from="B1B0" to="D0D1"/>
    </person>
    <person id="ped64" depart="320.00" type="pedestrian">
        <walk from="B0C0" to="F0E0"/>
    </person>
    <person id="ped65" depart="325.00" type="pedestrian">
        <walk from="E1E2" to="C2C1"/>
    </person>
    <person id="ped66" depart="330.00" type="pedestrian">
        <walk from="C2D2" to="F2E2.65.00"/>
    </person>
    <person id="ped67" depart="335.00" type="pedestrian">
        <walk from="A1A2" to="F1F2"/>
    </person>
    <person id="ped68" depart="340.00" type="pedestrian">
        <walk from="F1E1" to="B0C0"/>
    </person>
    <person id="ped69" depart="345.00" type="pedestrian">
        <walk from="A0A1" to="A1A0"/>
    </person>
    <person id="ped70" depart="350.00" type="pedestrian">
        <walk from="A1A2" to="E0F0"/>
    </person>
    <person id="ped71" depart="355.00" type="pedestrian">
        <walk from="E0F0" to="D2E2"/>
    </person>
    <person id="ped72" depart="360.00" type="pedestrian">
        <walk from="A0A1" to="F0F1"/>
    </person>
    <person id="ped73" depart="365.00" type="pedestrian">
        <walk from="B2B1" to="C0C1"/>
    </person>
    <person id="ped74" depart="370.00" type="pedestrian">
        <walk from="F1F2" to="D1D0"/>
    </person>
    <person id="ped75" depart="375.00" type="pedestrian">
        <walk from="B1C1" to="F1F0"/>
    </person>
    <person id="ped76" depart="380.00" type="pedestrian">
        <walk from="E2E1" to="B2B1"/>
    </person>
    <person id="ped77" depart="385.00" type="pedestrian">
        <walk from="D0D1" to="B2B1"/>
    </person>
    <person id="ped78" depart="390.00" type="pedestrian">
        <walk from="A1A2" to="B2B1"/>
    </person>
    <person id="ped79" depart="395.00" type="pedestrian">
        <walk from="B1C1" to="A2A1"/>
    </person>
    <person id="ped80" depart="400.00" type="pedestrian">
        <walk from="D0D1" to="E1F1"/>
    </person>
    <person id="ped81" depart="405.00" type="pedestrian">
        <walk from="C1C2" to="C0C1"/>
    </person>
    <person id="ped82" depart="410.00" type="pedestrian">
        <walk from="B1C1" to="B2B1"/>
    </person>
    <person id="ped83" depart="415.00" type="pedestrian">
        <walk from="C0C1" to="D1E1"/>
    </person>
    <person id="ped84" depart="420.00" type="pedestrian">
        <walk from="D2C2" to="B1B2"/>
    </person>
    <person id="ped85" depart="425.00" type="pedestrian">
        <walk from="E2D2" to="A2A1.130.00"/>
    </person>
    <person id="ped86" depart="430.00" type="pedestrian">
        <walk from="E2D2" to="E1E2"/>
    </person>
    <person id="ped87" depart="435.00" type="pedestrian">
        <walk from="D1D2" to="F0F1"/>
    </person>
    <person id="ped88" depart="440.00" type="pedestrian">
        <walk from="A0A1" to="A1A0"/>
    </person>
    <person id="ped89" depart="445.00" type="pedestrian">
        <walk from="D2E2" to="B0A0"/>
    </person>
    <person id="ped90" depart="450.00" type="pedestrian">
        <walk from="B1B0" to="A2A1"/>
    </person>
    <person id="ped91" depart="455.00" type="pedestrian">
        <walk from="B0A0" to="F1F0"/>
    </person>
    <person id="ped92" depart="460.00" type="pedestrian">
        <walk from="A1A0" to="E1E2"/>
    </person>
    <person id="ped93" depart="465.00" type="pedestrian">
        <walk from="D1E1" to="B1B0.130.00"/>
    </person>
    <person id="ped94" depart="470.00" type="pedestrian">
        <walk from="D0C0" to="F1F0"/>
    </person>
    <person id="ped95" depart="475.00" type="pedestrian">
        <walk from="C0C1" to="F1E1"/>
    </person>
    <person id="ped96" depart="480.00" type="pedestrian">
        <walk from="C2B2" to="D1D0.130.00"/>
    </person>
    <person id="ped97" depart="485.00" type="pedestrian">
        <walk from="D0D1" to="B1B0"/>
    </person>
    <person id="ped98" depart="490.00" type="pedestrian">
        <walk from="F1F2" to="C1C0.130.00"/>
    </person>
    <person id="ped99" depart="495.00" type="pedestrian">
        <walk from="E2E1" to="A2A1"/>
    </person>
    <person id="ped100" depart="500.00" type="pedestrian">
        <walk from="F1F0" to="E2E1"/>
    </person>
    <person id="ped101" depart="505.00" type="pedestrian">
        <walk from="D1D2" to="E0E1"/>
    </person>
    <person id="ped102" depart="510.00" type="pedestrian">
        <walk from="B1C1" to="C2C1"/>
    </person>
    <person id="ped103" depart="515.00" type="pedestrian">
        <walk from="D0D1" to="F2F1"/>
    </person>
    <person id="ped104" depart="520.00" type="pedestrian">
        <walk from="A1A0" to="E1E0"/>
    </person>
    <person id="ped105" depart="525.00" type="pedestrian">
        <walk from="F2E2" to="F1F0"/>
    </person>
    <person id="ped106" depart="530.00" type="pedestrian">
        <walk from="A1B1" to="D1E1"/>
    </person>
    <person id="ped107" depart="535.00" type="pedestrian">
        <walk from="D1D2" to="A2B2"/>
    </person>
    <person id="ped108" depart="540.00" type="pedestrian">
        <walk from="F2F1" to="A0B0"/>
    </person>
    <person id="ped109" depart="545.00" type="pedestrian">
        <walk from="C1C2" to="A2A1"/>
    </person>
    <person id="ped110" depart="550.00" type="pedestrian">
        <walk from="F2E2" to="C1C2"/>
    </person>
    <person id="ped111" depart="555.00" type="pedestrian">
        <walk from="B1B2" to="C0D0"/>
    </person>
    <person id="ped112" depart="560.00" type="pedestrian">
        <walk from="A1A0" to="D1D0"/>
    </person>
    <person id="ped113" depart="565.00" type="pedestrian">
        <walk from="D2D1" to="F1E1"/>
    </person>
    <person id="ped114" depart="570.00" type="pedestrian">
        <walk from="B1B2" to="E0D0"/>
    </person>
    <person id="ped115" depart="575.00" type="pedestrian">
        <walk from="B0B1" to="E2D2"/>
    </person>
    <person id="ped116" depart="580.00" type="pedestrian">
        <walk from="F0F1" to="F1F2"/>
    </person>
    <person id="ped117" depart="585.00" type="pedestrian">
        <walk from="E0D0" to="D1D2"/>
    </person>
    <person id="ped118" depart="590.00" type="pedestrian">
        <walk from="E2E1" to="C2C1"/>
    </person>
    <person id="ped119" depart="595.00" type="pedestrian">
        <walk from="B2B1" to="E2D2"/>
    </person>
    <person id="ped120" depart="600.00" type="pedestrian">
        <walk from="C2C1" to="C1B1"/>
    </person>
    <person id="ped121" depart="605.00" type="pedestrian">
        <walk from="C2C1" to="B0A0"/>
    </person>
    <person id="ped122" depart="610.00" type="pedestrian">
        <walk from="B0A0" to="F2F1"/>
    </person>
    <person id="ped123" depart="615.00" type="pedestrian">
        <walk from="B2A2" to="D2D1"/>
    </person>
    <person id="ped124" depart="620.00" type="pedestrian">
        <walk from="C1C0" to="C2C1"/>
    </person>
    <person id="ped125" depart="625.00" type="pedestrian">
        <walk from="D1C1" to="E0E1"/>
    </person>
    <person id="ped126" depart="630.00" type="pedestrian">
        <walk from="B1B2" to="E2F2"/>
    </person>
    <person id="ped127" depart="635.00" type="pedestrian">
        <walk from="E0E1" to="E1F1"/>
    </person>
    <person id="ped128" depart="640.00" type="pedestrian">
        <walk from="A1A0" to="D1D0"/>
    </person>
    <person id="ped129" depart="645.00" type="pedestrian">
        <walk from="E2E1" to="B2A2"/>
    </person>
    <person id="ped130" depart="650.00" type="pedestrian">
        <walk from="E0E1" to="B2B1"/>
    </person>
    <person id="ped131" depart="655.00" type="pedestrian">
        <walk from="C1C2" to="A1B1"/>
    </person>
    <person id="ped132" depart="660.00" type="pedestrian">
        <walk from="F1F2" to="D0C0"/>
    </person>
    <person id="ped133" depart="665.00" type="pedestrian">
        <walk from="F1F2" to="D1D0"/>
    </person>
    <person id="ped134" depart="670.00" type="pedestrian">
        <walk from="E1D1" to="F0F1"/>
    </person>
    <person id="ped135" depart="675.00" type="pedestrian">
        <walk from="D0D1" to="D2D1"/>
    </person>
    <person id="ped136" depart="680.00" type="pedestrian">
        <walk from="A2A1" to="E1E0"/>
    </person>
    <person id="ped137" depart="685.00" type="pedestrian">
        <walk from="B2C2.65.00" to="E1E2"/>
    </person>
    <person id="ped138" depart="690.00" type="pedestrian">
        <walk from="D1D0" to="B2A2"/>
    </person>
    <person id="ped139" depart="695.00" type="pedestrian">
        <walk from="F2F1" to="C0C1"/>
    </person>
    <person id="ped140" depart="700.00" type="pedestrian">
        <walk from="B1C1" to="F0E0"/>
    </person>
    <person id="ped141" depart="705.00" type="pedestrian">
        <walk from="D1D0.130.00" to="D2D1"/>
    </person>
    <person id="ped142" depart="710.00" type="pedestrian">
        <walk from="B2C2" to="A1A0"/>
    </person>
    <person id="ped143" depart="715.00" type="pedestrian">
        <walk from="A0A1" to="E2D2"/>
    </person>
    <person id="ped144" depart="720.00" type="pedestrian">
        <walk from="C2D2" to="D1C1"/>
    </person>
    <person id="ped145" depart="725.00" type="pedestrian">
        <walk from="F1F2" to="D2D1"/>
    </person>
    <person id="ped146" depart="730.00" type="pedestrian">
        <walk from="C2C1" to="D1D2"/>
    </person>
    <person id="ped147" depart="735.00" type="pedestrian">
        <walk from="C0C1" to="A0A1"/>
    </person>
    <person id="ped148" depart="740.00" type="pedestrian">
        <walk from="C0C1" to="C2C1"/>
    </person>
    <person id="ped149" depart="745.00" type="pedestrian">
        <walk from="A1A2" to="C1C2"/>
    </person>
    <person id="ped150" depart="750.00" type="pedestrian">
        <walk from="D1D0" to="A1A0"/>
    </person>
    <person id="ped151" depart="755.00" type="pedestrian">
        <walk from="C2B2" to="F0F1"/>
    </person>
    <person id="ped152" depart="760.00" type="pedestrian">
        <walk from="B1B2" to="B0A0"/>
    </person>
    <person id="ped153" depart="765.00" type="pedestrian">
        <walk from="D1E1" to="D2D1"/>
    </person>
    <person id="ped154" depart="770.00" type="pedestrian">
        <walk from="C1B1" to="F0F1"/>
    </person>
    <person id="ped155" depart="775.00" type="pedestrian">
        <walk from="B2A2" to="E1F1"/>
    </person>
    <person id="ped156" depart="780.00" type="pedestrian">
        <walk from="B1B2" to="D0E0"/>
    </person>
    <person id="ped157" depart="785.00" type="pedestrian">
        <walk from="B0C0" to="F0F1"/>
    </person>
    <person id="ped158" depart="790.00" type="pedestrian">
        <walk from="D0D1" to="F1F2"/>
    </person>
    <person id="ped159" depart="795.00" type="pedestrian">
        <walk from="B2A2" to="A0A1"/>
    </person>
    <person id="ped160" depart="800.00" type="pedestrian">
        <walk from="F2F1" to="D0D1"/>
    </person>
    <person id="ped161" depart="805.00" type="pedestrian">
        <walk from="C0C1" to="F1F0"/>
    </person>
    <person id="ped162" depart="810.00" type="pedestrian">
        <walk from="E1E0" to="D2D1"/>
    </person>
    <person id="ped163" depart="815.00" type="pedestrian">
        <walk from="C1B1" to="C0C1"/>
    </person>
    <person id="ped164" depart="820.00" type="pedestrian">
        <walk from="C1C2" to="C2C1"/>
    </person>
    <person id="ped165" depart="825.00" type="pedestrian">
        <walk from="E1E2" to="D0C0"/>
    </person>
    <person id="ped166" depart="830.00" type="pedestrian">
        <walk from="B1B0" to="D1E1"/>
    </person>
    <person id="ped167" depart="835.00" type="pedestrian">
        <walk from="F2F1" to="B0A0"/>
    </person>
    <person id="ped168" depart="840.00" type="pedestrian">
        <walk from="C1C0" to="A1A0"/>
    </person>
    <person id="ped169" depart="845.00" type="pedestrian">
        <walk from="E2F2" to="B1B0"/>
    </person>
    <person id="ped170" depart="850.00" type="pedestrian">
        <walk from="C2C1" to="E0D0"/>
    </person>
    <person id="ped171" depart="855.00" type="pedestrian">
        <walk from="B1B2" to="C2B2"/>
    </person>
    <person id="ped172" depart="860.00" type="pedestrian">
        <walk from="B1C1.65.00" to="B2A2"/>
    </person>
    <person id="ped173" depart="865.00" type="pedestrian">
        <walk from="D1D2" to="C0C1"/>
    </person>
    <person id="ped174" depart="870.00" type="pedestrian">
        <walk from="F1F0" to="B2A2"/>
    </person>
    <person id="ped175" depart="875.00" type="pedestrian">
        <walk from="F0F1" to="E2E1"/>
    </person>
    <person id="ped176" depart="880.00" type="pedestrian">
        <walk from="C2C1" to="B0B1"/>
    </person>
    <person id="ped177" depart="885.00" type="pedestrian">
        <walk from="A2A1" to="E1E2"/>
    </person>
    <person id="ped178" depart="890.00" type="pedestrian">
        <walk from="F1F0" to="A1A0"/>
    </person>
    <person id="ped179" depart="895.00" type="pedestrian">
        <walk from="E2F2" to="C2C1"/>
    </person>
    <person id="ped180" depart="900.00" type="pedestrian">
        <walk from="D0D1.130.00" to="A1A0"/>
    </person>
    <person id="ped181" depart="905.00" type="pedestrian">
        <walk from="B1B0" to="D0C0"/>
    </person>
    <person id="ped182" depart="910.00" type="pedestrian">
        <walk from="D1D2" to="F1F2"/>
    </person>
    <person id="ped183" depart="915.00" type="pedestrian">
        <walk from="F1F0" to="D2D1"/>
    </person>
    <person id="ped184" depart="920.00" type="pedestrian">
        <walk from="C2C1" to="F1F0"/>
    </person>
    <person id="ped185" depart="925.00" type="pedestrian">
        <walk from="C1C0" to="E2D2"/>
    </person>
    <person id="ped186" depart="930.00" type="pedestrian">
        <walk from="D1E1" to="C0D0"/>
    </person>
    <person id="ped187" depart="935.00" type="pedestrian">
        <walk from="B0B1" to="A1A0"/>
    </person>
    <person id="ped188" depart="940.00" type="pedestrian">
        <walk from="E2D2" to="F0F1"/>
    </person>
    <person id="ped189" depart="945.00" type="pedestrian">
        <walk from="E1E0" to="C2D2"/>
    </person>
    <person id="ped190" depart="950.00" type="pedestrian">
        <walk from="C1C2.130.00" to="A1A2"/>
    </person>
    <person id="ped191" depart="955.00" type="pedestrian">
        <walk from="A2A1" to="D0D1"/>
    </person>
    <person id="ped192" depart="960.00" type="pedestrian">
        <walk from="E1E0" to="C1C2"/>
    </person>
    <person id="ped193" depart="965.00" type="pedestrian">
        <walk from="E2E1" to="C2D2"/>
    </person>
    <person id="ped194" depart="970.00" type="pedestrian">
        <walk from="B1B2" to="E0D0"/>
    </person>
    <person id="ped195" depart="975.00" type="pedestrian">
        <walk from="A2B2" to="E0E1"/>
    </person>
    <person id="ped196" depart="980.00" type="pedestrian">
        <walk from="E0E1" to="C2C1"/>
    </person>
    <person id="ped197" depart="985.00" type="pedestrian">
        <walk from="D2D1" to="C1C0"/>
    </person>
    <person id="ped198" depart="990.00" type="pedestrian">
        <walk from="A2A1" to="C0B0"/>
    </person>
    <person id="ped199" depart="995.00" type="pedestrian">
        <walk from="F2F1" to="C2C1"/>
    </person>
    <person id="ped200" depart="1000.00" type="pedestrian">
        <walk from="A1A2" to="D0C0"/>
    </person>
    <person id="ped201" depart="1005.00" type="pedestrian">
        <walk from="C0C1" to="B1B0"/>
    </person>
    <person id="ped202" depart="1010.00" type="pedestrian">
        <walk from="E0F0" to="F2F1"/>
    </person>
    <person id="ped203" depart="1015.00" type="pedestrian">
        <walk from="D2D1" to="E1E0"/>
    </person>
    <person id="ped204" depart="1020.00" type="pedestrian">
        <walk from="F0E0" to="A0A1"/>
    </person>
    <person id="ped205" depart="1025.00" type="pedestrian">
        <walk from="C2C1" to="B1B2"/>
    </person>
    <person id="ped206" depart="1030.00" type="pedestrian">
        <walk from="B1B0" to="F0F1"/>
    </person>
    <person id="ped207" depart="1035.00" type="pedestrian">
        <walk from="D2D1" to="B1C1"/>
    </person>
    <person id="ped208" depart="1040.00" type="pedestrian">
        <walk from="D1D0" to="A2B2"/>
    </person>
    <person id="ped209" depart="1045.00" type="pedestrian">
        <walk from="D1D2" to="C2B2"/>
    </person>
    <person id="ped210" depart="1050.00" type="pedestrian">
        <walk from="D2D1" to="B1B0"/>
    </person>
    <person id="ped211" depart="1055.00" type="pedestrian">
        <walk from="D2E2" to="C0D0.65.00"/>
    </person>
    <person id="ped212" depart="1060.00" type="pedestrian">
        <walk from="F1F2" to="F0E0"/>
    </person>
    <person id="ped213" depart="1065.00" type="pedestrian">
        <walk from="E0E1" to="D1D2"/>
    </person>
    <person id="ped214" depart="1070.00" type="pedestrian">
        <walk from="A0A1" to="C0C1"/>
    </person>
    <person id="ped215" depart="1075.00" type="pedestrian">
        <walk from="E1D1" to="F2F1"/>
    </person>
    <person id="ped216" depart="1080.00" type="pedestrian">
        <walk from="C1C2" to="F0F1"/>
    </person>
    <person id="ped217" depart="1085.00" type="pedestrian">
        <walk from="B0B1" to="E1E2"/>
    </person>
    <person id="ped218" depart="1090.00" type="pedestrian">
        <walk from="B0B1" to="D1C1"/>
    </person>
    <person id="ped219" depart="1095.00" type="pedestrian">
        <walk from="E0E1" to="B1B0"/>
    </person>
    <person id="ped220" depart="1100.00" type="pedestrian">
        <walk from="B2A2" to="C0C1"/>
    </person>
    <person id="ped221" depart="1105.00" type="pedestrian">
        <walk from="A0A1" to="C0C1"/>
    </person>
    <person id="ped222" depart="1110.00" type="pedestrian">
        <walk from="D1D2" to="F1F2"/>
    </person>
    <person id="ped223" depart="1115.00" type="pedestrian">
        <walk from="B2A2" to="D2D1"/>
    </person>
    <person id="ped224" depart="1120.00" type="pedestrian">
        <walk from="D0C0" to="F0F1"/>
    </person>
    <person id="ped225" depart="1125.00" type="pedestrian">
        <walk from="B2B1" to="F1F0"/>
    </person>
    <person id="ped226" depart="1130.00" type="pedestrian">
        <walk from="A2B2" to="F1F2"/>
    </person>
    <person id="ped227" depart="1135.00" type="pedestrian">
        <walk from="E1E0" to="C0C1"/>
    </person>
    <person id="ped228" depart="1140.00" type="pedestrian">
        <walk from="C0C1" to="A1A2"/>
    </person>
    <person id="ped229" depart="1145.00" type="pedestrian">
        <walk from="E1F1" to="F2F1"/>
    </person>
    <person id="ped230" depart="1150.00" type="pedestrian">
        <walk from="B2B1" to="D0C0"/>
    </person>
    <person id="ped231" depart="1155.00" type="pedestrian">
        <walk from="B0C0" to="D2C2"/>
    </person>
    <person id="ped232" depart="1160.00" type="pedestrian">
        <walk from="A1A2" to="F0F1"/>
    </person>
    <person id="ped233" depart="1165.00" type="pedestrian">
        <walk from="D2C2" to="B1B0"/>
    </person>
    <person id="ped234" depart="1170.00" type="pedestrian">
        <walk from="B1C1" to="F2F1"/>
    </person>
    <person id="ped235" depart="1175.00" type="pedestrian">
        <walk from="E1E2" to="A1A0"/>
    </person>
    <person id="ped236" depart="1180.00" type="pedestrian">
        <walk from="E1E2" to="B2C2"/>
    </person>
    <person id="ped237" depart="1185.00" type="pedestrian">
        <walk from="D0E0" to="C1C2"/>
    </person>
    <person id="ped238" depart="1190.00" type="pedestrian">
        <walk from="D1D0" to="A1B1"/>
    </person>
    <person id="ped239" depart="1195.00" type="pedestrian">
        <walk from="D2E2" to="D1D0"/>
    </person>
    <person id="ped240" depart="1200.00" type="pedestrian">
        <walk from="D1D2" to="C0D0"/>
    </person>
    <person id="ped241" depart="1205.00" type="pedestrian">
        <walk from="D2D1" to="E1E0"/>
    </person>
    <person id="ped242" depart="1210.00" type="pedestrian">
        <walk from="B2B1" to="E2F2"/>
    </person>
    <person id="ped243" depart="1215.00" type="pedestrian">
        <walk from="F2E2" to="B0B1"/>
    </person>
    <person id="ped244" depart="1220.00" type="pedestrian">
        <walk from="D0E0" to="B1C1"/>
    </person>
    <person id="ped245" depart="1225.00" type="pedestrian">
        <walk from="A2A1" to="B1A1"/>
    </person>
    <person id="ped246" depart="1230.00" type="pedestrian">
        <walk from="D2D1" to="C0C1"/>
    </person>
    <person id="ped247" depart="1235.00" type="pedestrian">
        <walk from="B1B2" to="C0B0"/>
    </person>
    <person id="ped248" depart="1240.00" type="pedestrian">
        <walk from="E0E1" to="E1E0"/>
    </person>
    <person id="ped249" depart="1245.00" type="pedestrian">
        <walk from="E1E2" to="A1A0"/>
    </person>
    <person id="ped250" depart="1250.00" type="pedestrian">
        <walk from="D0D1" to="D2D1"/>
    </person>
    <person id="ped251" depart="1255.00" type="pedestrian">
        <walk from="C0C1" to="C1C0"/>
    </person>
    <person id="ped252" depart="1260.00" type="pedestrian">
        <walk from="B0B1" to="C2B2"/>
    </person>
    <person id="ped253" depart="1265.00" type="pedestrian">
        <walk from="D1D0" to="A2B2"/>
    </person>
    <person id="ped254" depart="1270.00" type="pedestrian">
        <walk from="D1D2" to="B1B2"/>
    </person>
    <person id="ped255" depart="1275.00" type="pedestrian">
        <walk from="B2C2" to="D2D1"/>
    </person>
    <person id="ped256" depart="1280.00" type="pedestrian">
        <walk from="B1B0" to="C0C1"/>
    </person>
    <person id="ped257" depart="1285.00" type="pedestrian">
        <walk from="D0D1" to="E1E0"/>
    </person>
    <person id="ped258" depart="1290.00" type="pedestrian">
        <walk from="F1F2" to="C1C0"/>
    </person>
    <person id="ped259" depart="1295.00" type="pedestrian">
        <walk from="F0F1" to="C1B1"/>
    </person>
    <person id="ped260" depart="1300.00" type="pedestrian">
        <walk from="C2D2" to="C1B1"/>
    </person>
    <person id="ped261" depart="1305.00" type="pedestrian">
        <walk from="D0E0" to="C1B1"/>
    </person>
    <person id="ped262" depart="1310.00" type="pedestrian">
        <walk from="A0A1" to="D2C2"/>
    </person>
    <person id="ped263" depart="1315.00" type="pedestrian">
        <walk from="A0A1" to="D1D2"/>
    </person>
    <person id="ped264" depart="1320.00" type="pedestrian">
        <walk from="E2F2" to="C2B2"/>
    </person>
    <person id="ped265" depart="1325.00" type="pedestrian">
        <walk from="D1D0" to="F0F1.130.00"/>
    </person>
    <person id="ped266" depart="1330.00" type="pedestrian">
        <walk from="A2A1" to="C1C2.130.00"/>
    </person>
    <person id="ped267" depart="1335.00" type="pedestrian">
        <walk from="C2C1" to="B1B2"/>
    </person>
    <person id="ped268" depart="1340.00" type="pedestrian">
        <walk from="F0F1" to="D1D2"/>
    </person>
    <person id="ped269" depart="1345.00" type="pedestrian">
        <walk from="B2B1" to="E2D2.65.00"/>
    </person>
    <person id="ped270" depart="1350.00" type="pedestrian">
        <walk from="E1E2" to="C1D1"/>
    </person>
    <person id="ped271" depart="1355.00" type="pedestrian">
        <walk from="B2C2" to="E1E0"/>
    </person>
    <person id="ped272" depart="1360.00" type="pedestrian">
        <walk from="A2A1" to="E1E2"/>
    </person>
    <person id="ped273" depart="1365.00" type="pedestrian">
        <walk from="C0D0" to="A0A1"/>
    </person>
    <person id="ped274" depart="1370.00" type="pedestrian">
        <walk from="A0B0" to="C2B2"/>
    </person>
    <person id="ped275" depart="1375.00" type="pedestrian">
        <walk from="E0F0" to="F1F0"/>
    </person>
    <person id="ped276" depart="1380.00" type="pedestrian">
        <walk from="A2A1" to="B2C2.65.00"/>
    </person>
    <person id="ped277" depart="1385.00" type="pedestrian">
        <walk from="B1B2" to="C2D2"/>
    </person>
    <person id="ped278" depart="1390.00" type="pedestrian">
        <walk from="B0B1" to="D1D0"/>
    </person>
    <person id="ped279" depart="1395.00" type="pedestrian">
        <walk from="F1F2" to="C0C1"/>
    </person>
    <person id="ped280" depart="1400.00" type="pedestrian">
        <walk from="A0A1" to="E0E1"/>
    </person>
    <person id="ped281" depart="1405.00" type="pedestrian">
        <walk from="B2B1" to="C1B1"/>
    </person>
    <person id="ped282" depart="1410.00" type="pedestrian">
        <walk from="D1D0" to="B1B2"/>
    </person>
    <person id="ped283" depart="1415.00" type="pedestrian">
        <walk from="B2C2" to="B1B0"/>
    </person>
    <person id="ped284" depart="1420.00" type="pedestrian">
        <walk from="B2B1.130.00" to="C2C1"/>
    </person>
    <person id="ped285" depart="1425.00" type="pedestrian">
        <walk from="F2F1" to="D1C1"/>
    </person>
    <person id="ped286" depart="1430.00" type="pedestrian">
        <walk from="E2D2" to="E1E2"/>
    </person>
    <person id="ped287" depart="1435.00" type="pedestrian">
        <walk from="C1C0" to="A0B0"/>
    </person>
    <person id="ped288" depart="1440.00" type="pedestrian">
        <walk from="D1D0" to="A1A0"/>
    </person>
    <person id="ped289" depart="1445.00" type="pedestrian">
        <walk from="E2E1" to="F1F0"/>
    </person>
    <person id="ped290" depart="1450.00" type="pedestrian">
        <walk from="E1E0" to="E0E1"/>
    </person>
    <person id="ped291" depart="1455.00" type="pedestrian">
        <walk from="B2A2" to="F1F2"/>
    </person>
    <person id="ped292" depart="1460.00" type="pedestrian">
        <walk from="A0B0" to="E0E1"/>
    </person>
    <person id="ped293" depart="1465.00" type="pedestrian">
        <walk from="E1D1" to="B2C2"/>
    </person>
    <person id="ped294" depart="1470.00" type="pedestrian">
        <walk from="F0E0" to="D1D0"/>
    </person>
    <person id="ped295" depart="1475.00" type="pedestrian">
        <walk from="C0B0" to="F1F2"/>
    </person>
    <person id="ped296" depart="1480.00" type="pedestrian">
        <walk from="A2B2" to="D2C2"/>
    </person>
    <person id="ped297" depart="1485.00" type="pedestrian">
        <walk from="F0E0" to="D1D0"/>
    </person>
    <person id="ped298" depart="1490.00" type="pedestrian">
        <walk from="F1F2" to="C2C1"/>
    </person>
    <person id="ped299" depart="1495.00" type="pedestrian">
        <walk from="A2B2" to="E1E0"/>
    </person>
    <person id="ped300" depart="1500.00" type="pedestrian">
        <walk from="B2A2" to="A1A0"/>
    </person>
    <person id="ped301" depart="1505.00" type="pedestrian">
        <walk from="E1E2" to="B0B1"/>
    </person>
    <person id="ped302" depart="1510.00" type="pedestrian">
        <walk from="E0F0" to="C1B1.65.00"/>
    </person>
    <person id="ped303" depart="1515.00" type="pedestrian">
        <walk from="C1D1" to="C0C1"/>
    </person>
    <person id="ped304" depart="1520.00" type="pedestrian">
        <walk from="E1D1" to="A1A0"/>
    </person>
    <person id="ped305" depart="1525.00" type="pedestrian">
        <walk from="B1C1" to="F0F1"/>
    </person>
    <person id="ped306" depart="1530.00" type="pedestrian">
        <walk from="A1A2" to="E1E2"/>
    </person>
    <person id="ped307" depart="1535.00" type="pedestrian">
        <walk from="F1F2" to="A1A0"/>
    </person>
    <person id="ped308" depart="1540.00" type="pedestrian">
        <walk from="E1E2" to="C0D0"/>
    </person>
    <person id="ped309" depart="1545.00" type="pedestrian">
        <walk from="B1A1" to="B0A0"/>
    </person>
    <person id="ped310" depart="1550.00" type="pedestrian">
        <walk from="A1A0" to="E0E1"/>
    </person>
    <person id="ped311" depart="1555.00" type="pedestrian">
        <walk from="F1F2" to="A0A1"/>
    </person>
    <person id="ped312" depart="1560.00" type="pedestrian">
        <walk from="D0C0" to="E1E2"/>
    </person>
    <person id="ped313" depart="1565.00" type="pedestrian">
        <walk from="C1C0.130.00" to="A1B1"/>
    </person>
    <person id="ped314" depart="1570.00" type="pedestrian">
        <walk from="A2A1" to="B1C1"/>
    </person>
    <person id="ped315" depart="1575.00" type="pedestrian">
        <walk from="E0F0" to="A0A1"/>
    </person>
    <person id="ped316" depart="1580.00" type="pedestrian">
        <walk from="D1C1" to="A2A1"/>
    </person>
    <person id="ped317" depart="1585.00" type="pedestrian">
        <walk from="C2D2" to="D1D2"/>
    </person>
    <person id="ped318" depart="1590.00" type="pedestrian">
        <walk from="A2B2" to="A1A2"/>
    </person>
    <person id="ped319" depart="1595.00" type="pedestrian">
        <walk from="B2A2" to="D2E2"/>
    </person>
    <person id="ped320" depart="1600.00" type="pedestrian">
        <walk from="D1C1.65.00" to="B0B1"/>
    </person>
    <person id="ped321" depart="1605.00" type="pedestrian">
        <walk from="C1C0" to="E1E0"/>
    </person>
    <person id="ped322" depart="1610.00" type="pedestrian">
        <walk from="F0F1" to="E1D1"/>
    </person>
    <person id="ped323" depart="1615.00" type="pedestrian">
        <walk from="C2C1" to="A1B1"/>
    </person>
    <person id="ped324" depart="1620.00" type="pedestrian">
        <walk from="A1A0" to="E1E2"/>
    </person>
    <person id="ped325" depart="1625.00" type="pedestrian">
        <walk from="F0F1" to="D2D1"/>
    </person>
    <person id="ped326" depart="1630.00" type="pedestrian">
        <walk from="F2F1" to="C1C0"/>
    </person>
    <person id="ped327" depart="1635.00" type="pedestrian">
        <walk from="C2C1" to="A1A2"/>
    </person>
    <person id="ped328" depart="1640.00" type="pedestrian">
        <walk from="D1D2" to="B0B1"/>
    </person>
    <person id="ped329" depart="1645.00" type="pedestrian">
        <walk from="B2B1" to="F1F2"/>
    </person>
    <person id="ped330" depart="1650.00" type="pedestrian">
        <walk from="F1E1" to="A0A1"/>
    </person>
    <person id="ped331" depart="1655.00" type="pedestrian">
        <walk from="B1C1.65.00" to="D0D1"/>
    </person>
    <person id="ped332" depart="1660.00" type="pedestrian">
        <walk from="D2C2" to="C1D1"/>
    </person>
    <person id="ped333" depart="1665.00" type="pedestrian">
        <walk from="B2B1" to="D1E1.65.00"/>
    </person>
    <person id="ped334" depart="1670.00" type="pedestrian">
        <walk from="A1B1" to="D1D2"/>
    </person>
    <person id="ped335" depart="1675.00" type="pedestrian">
        <walk from="D2D1" to="C1C2"/>
    </person>
    <person id="ped336" depart="1680.00" type="pedestrian">
        <walk from="F1F0" to="C0C1"/>
    </person>
    <person id="ped337" depart="1685.00" type="pedestrian">
        <walk from="A2A1" to="A0A1"/>
    </person>
    <person id="ped338" depart="1690.00" type="pedestrian">
        <walk from="E1D1" to="A1A2"/>
    </person>
    <person id="ped339" depart="1695.00" type="pedestrian">
        <walk from="C2B2" to="F0E0"/>
    </person>
    <person id="ped340" depart="1700.00" type="pedestrian">
        <walk from="A1A2" to="F1F2"/>
    </person>
    <person id="ped341" depart="1705.00" type="pedestrian">
        <walk from="B2C2" to="C1C2"/>
    </person>
    <person id="ped342" depart="1710.00" type="pedestrian">
        <walk from="E0E1" to="D1D0"/>
    </person>
    <person id="ped343" depart="1715.00" type="pedestrian">
        <walk from="D1E1" to="D0E0"/>
    </person>
    <person id="ped344" depart="1720.00" type="pedestrian">
        <walk from="D2C2" to="F0E0"/>
    </person>
    <person id="ped345" depart="1725.00" type="pedestrian">
        <walk from="F2F1" to="C1C2"/>
    </person>
    <person id="ped346" depart="1730.00" type="pedestrian">
        <walk from="D0D1" to="C2C1"/>
    </person>
    <person id="ped347" depart="1735.00" type="pedestrian">
        <walk from="C2C1" to="C1D1"/>
    </person>
    <person id="ped348" depart="1740.00" type="pedestrian">
        <walk from="D2D1" to="E1E2"/>
    </person>
    <person id="ped349" depart="1745.00" type="pedestrian">
        <walk from="B1B2" to="A2A1"/>
    </person>
    <person id="ped350" depart="1750.00" type="pedestrian">
        <walk from="D1D0" to="F0F1"/>
    </person>
    <person id="ped351" depart="1755.00" type="pedestrian">
        <walk from="B0B1" to="B1B2"/>
    </person>
    <person id="ped352" depart="1760.00" type="pedestrian">
        <walk from="C1B1.65.00" to="D0C0"/>
    </person>
    <person id="ped353" depart="1765.00" type="pedestrian">
        <walk from="A0A1" to="F0F1"/>
    </person>
    <person id="ped354" depart="1770.00" type="pedestrian">
        <walk from="B1B2" to="D1D2"/>
    </person>
    <person id="ped355" depart="1775.00" type="pedestrian">
        <walk from="A1A2" to="D0E0"/>
    </person>
    <person id="ped356" depart="1780.00" type="pedestrian">
        <walk from="D2C2" to="B0A0"/>
    </person>
    <person id="ped357" depart="1785.00" type="pedestrian">
        <walk from="C1C2" to="C0C1"/>
    </person>
    <person id="ped358" depart="1790.00" type="pedestrian">
        <walk from="A0B0" to="C1C0"/>
    </person>
    <person id="ped359" depart="1795.00" type="pedestrian">
        <walk from="E0E1" to="E1E0"/>
    </person>
</routes>
