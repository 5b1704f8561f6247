<?xml version="1.0" encoding="UTF-8"?>

<!-- random: persons: written by v2x.world.sumo_scenarios from the validated output of
    <randomTrips net-file="random.net.xml" validate="true" threads="1" seed="199" begin="0" end="1800" pedestrians="true" prefix="ped" period="5.000" min-distance="150" length="true"/>
-->

<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="pedestrian" vClass="pedestrian" length="0.5" width="0.5" height="1.75"/>
    <person id="ped0" depart="0.00" type="pedestrian">
        <walk from="-406" to="-437"/>
    </person>
    <person id="ped1" depart="5.00" type="pedestrian">
        <walk from="-370" to="336"/>
    </person>
    <person id="ped2" depart="10.00" type="pedestrian">
        <walk from="-107" to="32"/>
    </person>
    <person id="ped3" depart="15.00" type="pedestrian">
        <walk from="-407" to="-348"/>
    </person>
    <person id="ped4" depart="20.00" type="pedestrian">
        <walk from="126" to="364"/>
    </person>
    <person id="ped5" depart="25.00" type="pedestrian">
        <walk from="-427" to="117"/>
    </person>
    <person id="ped6" depart="30.00" type="pedestrian">
        <walk from="376" to="321"/>
    </person>
    <person id="ped7" depart="35.00" type="pedestrian">
        <walk from="-97" to="-340"/>
    </person>
    <person id="ped8" depart="40.00" type="pedestrian">
        <walk from="103" to="20"/>
    </person>
    <person id="ped9" depart="45.00" type="pedestrian">
        <walk from="407" to="-385"/>
    </person>
    <person id="ped10" depart="50.00" type="pedestrian">
        <walk from="-427" to="348"/>
    </person>
    <person id="ped11" depart="55.00" type="pedestrian">
        <walk from="-473" to="376"/>
    </person>
    <person id="ped12" depart="60.00" type="pedestrian">
        <walk from="-427" to="-318"/>
    </person>
    <person id="ped13" depart="65.00" type="pedestrian">
        <walk from="385" to="-376"/>
    </person>
    <person id="ped14" depart="70.00" type="pedestrian">
        <walk from="377" to="53.108.33"/>
    </person>
    <person id="ped15" depart="75.00" type="pedestrian">
        <walk from="28" to="122"/>
    </person>
    <person id="ped16" depart="80.00" type="pedestrian">
        <walk from="353" to="124"/>
    </person>
    <person id="ped17" depart="85.00" type="pedestrian">
        <walk from="407" to="455"/>
    </person>
    <person id="ped18" depart="90.00" type="pedestrian">
        <walk from="-468" to="126"/>
    </person>
    <person id="ped19" depart="95.00" type="pedestrian">
        <walk from="-17" to="118"/>
    </person>
    <person id="ped20" depart="100.00" type="pedestrian">
        <walk from="126" to="468"/>
    </person>
    <person id="ped21" depart="105.00" type="pedestrian">
        <walk from="36" to="-107"/>
    </person>
    <person id="ped22" depart="110.00" type="pedestrian">
        <walk from="36" to="-296.32.15"/>
    </person>
    <person id="ped23" depart="115.00" type="pedestrian">
        <walk from="346" to="97"/>
    </person>
    <person id="ped24" depart="120.00" type="pedestrian">
        <walk from="36" to="126"/>
    </person>
    <person id="ped25" depart="125.00" type="pedestrian">
        <walk from="-125" to="411"/>
    </person>
    <person id="ped26" depart="130.00" type="pedestrian">
        <walk from="415" to="212"/>
    </person>
    <person id="ped27" depart="135.00" type="pedestrian">
        <walk from="34" to="-353"/>
    </person>
    <person id="ped28" depart="140.00" type="pedestrian">
        <walk from="-89" to="-473"/>
    </person>
    <person id="ped29" depart="145.00" type="pedestrian">
        <walk from="411" to="-49"/>
    </person>
    <person id="ped30" depart="150.00" type="pedestrian">
        <walk from="107" to="473"/>
    </person>
    <person id="ped31" depart="155.00" type="pedestrian">
        <walk from="50" to="-336"/>
    </person>
    <person id="ped32" depart="160.00" type="pedestrian">
        <walk from="-401" to="-118"/>
    </person>
    <person id="ped33" depart="165.00" type="pedestrian">
        <walk from="473" to="32"/>
    </person>
    <person id="ped34" depart="170.00" type="pedestrian">
        <walk from="126" to="-459"/>
    </person>
    <person id="ped35" depart="175.00" type="pedestrian">
        <walk from="-376" to="455"/>
    </person>
    <person id="ped36" depart="180.00" type="pedestrian">
        <walk from="-340" to="-11"/>
    </person>
    <person id="ped37" depart="185.00" type="pedestrian">
        <walk from="-40" to="-385"/>
    </person>
    <person id="ped38" depart="190.00" type="pedestrian">
        <walk from="-34" to="-406"/>
    </person>
    <person id="ped39" depart="195.00" type="pedestrian">
        <walk from="-473" to="117"/>
    </person>
    <person id="ped40" depart="200.00" type="pedestrian">
        <walk from="-118" to="335"/>
    </person>
    <person id="ped41" depart="205.00" type="pedestrian">
        <walk from="18" to="340"/>
    </person>
    <person id="ped42" depart="210.00" type="pedestrian">
        <walk from="385" to="-372"/>
    </person>
    <person id="ped43" depart="215.00" type="pedestrian">
        <walk from="-336" to="387"/>
    </person>
    <person id="ped44" depart="220.00" type="pedestrian">
        <walk from="-318" to="97"/>
    </person>
    <person id="ped45" depart="225.00" type="pedestrian">
        <walk from="455" to="-40"/>
    </person>
    <person id="ped46" depart="230.00" type="pedestrian">
        <walk from="-272" to="427"/>
    </person>
    <person id="ped47" depart="235.00" type="pedestrian">
        <walk from="212" to="127"/>
    </person>
    <person id="ped48" depart="240.00" type="pedestrian">
        <walk from="407" to="120"/>
    </person>
    <person id="ped49" depart="245.00" type="pedestrian">
        <walk from="30" to="50"/>
    </person>
    <person id="ped50" depart="250.00" type="pedestrian">
        <walk from="459" to="335"/>
    </person>
    <person id="ped51" depart="255.00" type="pedestrian">
        <walk from="415" to="-376"/>
    </person>
    <person id="ped52" depart="260.00" type="pedestrian">
        <walk from="459" to="-272"/>
    </person>
    <person id="ped53" depart="265.00" type="pedestrian">
        <walk from="-105" to="97"/>
    </person>
    <person id="ped54" depart="270.00" type="pedestrian">
        <walk from="-18" to="-387"/>
    </person>
    <person id="ped55" depart="275.00" type="pedestrian">
        <walk from="97" to="-401"/>
    </person>
    <person id="ped56" depart="280.00" type="pedestrian">
        <walk from="-272" to="-268"/>
    </person>
    <person id="ped57" depart="285.00" type="pedestrian">
        <walk from="120" to="-427"/>
    </person>
    <person id="ped58" depart="290.00" type="pedestrian">
        <walk from="120" to="-97"/>
    </person>
    <person id="ped59" depart="295.00" type="pedestrian">
        <walk from="-415.111.19" to="-53"/>
    </person>
    <person id="ped60" depart="300.00" type="pedestrian">
        <walk from="-407" to="449"/>
    </person>
    <person id="ped61" depart="305.00" type="pedestrian">
        <walk from="-427" to="-437"/>
    </person>
    <person id="ped62" depart="310.00" type="pedestrian">
        <walk from="117" to="370"/>
    </person>
    <person id="ped63" depart="315.00" type="pedestrian">
        <walk from="28" to="-321"/>
    </person>
    <person id="ped64" depart="320.00" type="pedestrian">
        <walk from="406" to="43"/>
    </person>
    <person id="ped65" depart="325.00" type="pedestrian">
        <walk from="-336" to="120"/>
    </person>
    <person id="ped66" depart="330.00" type="pedestrian">
        <walk from="-32" to="415"/>
    </person>
    <person id="ped67" depart="335.00" type="pedestrian">
        <walk from="364" to="-79"/>
    </person>
    <person id="ped68" depart="340.00" type="pedestrian">
        <walk from="-401" to="107"/>
    </person>
    <person id="ped69" depart="345.00" type="pedestrian">
        <walk from="117" to="-406"/>
    </person>
    <person id="ped70" depart="350.00" type="pedestrian">
        <walk from="103" to="53"/>
    </person>
    <person id="ped71" depart="355.00" type="pedestrian">
        <walk from="-125" to="50"/>
    </person>
    <person id="ped72" depart="360.00" type="pedestrian">
        <walk from="449" to="-32"/>
    </person>
    <person id="ped73" depart="365.00" type="pedestrian">
        <walk from="-50" to="-97"/>
    </person>
    <person id="ped74" depart="370.00" type="pedestrian">
        <walk from="-103" to="-120"/>
    </person>
    <person id="ped75" depart="375.00" type="pedestrian">
        <walk from="-125" to="340"/>
    </person>
    <person id="ped76" depart="380.00" type="pedestrian">
        <walk from="351" to="459"/>
    </person>
    <person id="ped77" depart="385.00" type="pedestrian">
        <walk from="34" to="294"/>
    </person>
    <person id="ped78" depart="390.00" type="pedestrian">
        <walk from="353" to="268"/>
    </person>
    <person id="ped79" depart="395.00" type="pedestrian">
        <walk from="-107" to="427"/>
    </person>
    <person id="ped80" depart="400.00" type="pedestrian">
        <walk from="-377" to="-415"/>
    </person>
    <person id="ped81" depart="405.00" type="pedestrian">
        <walk from="291" to="-415"/>
    </person>
    <person id="ped82" depart="410.00" type="pedestrian">
        <walk from="-385" to="-270"/>
    </person>
    <person id="ped83" depart="415.00" type="pedestrian">
        <walk from="473" to="127"/>
    </person>
    <person id="ped84" depart="420.00" type="pedestrian">
        <walk from="407" to="294"/>
    </person>
    <person id="ped85" depart="425.00" type="pedestrian">
        <walk from="415" to="423"/>
    </person>
    <person id="ped86" depart="430.00" type="pedestrian">
        <walk from="-36" to="455"/>
    </person>
    <person id="ped87" depart="435.00" type="pedestrian">
        <walk from="387" to="-376"/>
    </person>
    <person id="ped88" depart="440.00" type="pedestrian">
        <walk from="120" to="-377"/>
    </person>
    <person id="ped89" depart="445.00" type="pedestrian">
        <walk from="-126" to="-376"/>
    </person>
    <person id="ped90" depart="450.00" type="pedestrian">
        <walk from="-36" to="-268"/>
    </person>
    <person id="ped91" depart="455.00" type="pedestrian">
        <walk from="11" to="377"/>
    </person>
    <person id="ped92" depart="460.00" type="pedestrian">
        <walk from="-124" to="-335.35.39"/>
    </person>
    <person id="ped93" depart="465.00" type="pedestrian">
        <walk from="-362" to="-377"/>
    </person>
    <person id="ped94" depart="470.00" type="pedestrian">
        <walk from="-407" to="214"/>
    </person>
    <person id="ped95" depart="475.00" type="pedestrian">
        <walk from="272" to="-351"/>
    </person>
    <person id="ped96" depart="480.00" type="pedestrian">
        <walk from="385" to="-268"/>
    </person>
    <person id="ped97" depart="485.00" type="pedestrian">
        <walk from="385" to="364.76.74"/>
    </person>
    <person id="ped98" depart="490.00" type="pedestrian">
        <walk from="212" to="427"/>
    </person>
    <person id="ped99" depart="495.00" type="pedestrian">
        <walk from="-117" to="-124"/>
    </person>
    <person id="ped100" depart="500.00" type="pedestrian">
        <walk from="294" to="-282"/>
    </person>
    <person id="ped101" depart="505.00" type="pedestrian">
        <walk from="-340" to="-212"/>
    </person>
    <person id="ped102" depart="510.00" type="pedestrian">
        <walk from="381" to="36"/>
    </person>
    <person id="ped103" depart="515.00" type="pedestrian">
        <walk from="-28" to="459"/>
    </person>
    <person id="ped104" depart="520.00" type="pedestrian">
        <walk from="-122" to="362"/>
    </person>
    <person id="ped105" depart="525.00" type="pedestrian">
        <walk from="214" to="-346"/>
    </person>
    <person id="ped106" depart="530.00" type="pedestrian">
        <walk from="107" to="459"/>
    </person>
    <person id="ped107" depart="535.00" type="pedestrian">
        <walk from="-401" to="437"/>
    </person>
    <person id="ped108" depart="540.00" type="pedestrian">
        <walk from="-49" to="15"/>
    </person>
    <person id="ped109" depart="545.00" type="pedestrian">
        <walk from="117" to="-336"/>
    </person>
    <person id="ped110" depart="550.00" type="pedestrian">
        <walk from="473" to="-459"/>
    </person>
    <person id="ped111" depart="555.00" type="pedestrian">
        <walk from="387" to="-268"/>
    </person>
    <person id="ped112" depart="560.00" type="pedestrian">
        <walk from="449" to="401"/>
    </person>
    <person id="ped113" depart="565.00" type="pedestrian">
        <walk from="377" to="455"/>
    </person>
    <person id="ped114" depart="570.00" type="pedestrian">
        <walk from="15" to="321"/>
    </person>
    <person id="ped115" depart="575.00" type="pedestrian">
        <walk from="353" to="377"/>
    </person>
    <person id="ped116" depart="580.00" type="pedestrian">
        <walk from="-36" to="-85"/>
    </person>
    <person id="ped117" depart="585.00" type="pedestrian">
        <walk from="-449" to="124"/>
    </person>
    <person id="ped118" depart="590.00" type="pedestrian">
        <walk from="118" to="97"/>
    </person>
    <person id="ped119" depart="595.00" type="pedestrian">
        <walk from="50" to="459"/>
    </person>
    <person id="ped120" depart="600.00" type="pedestrian">
        <walk from="-18" to="214"/>
    </person>
    <person id="ped121" depart="605.00" type="pedestrian">
        <walk from="212" to="-272"/>
    </person>
    <person id="ped122" depart="610.00" type="pedestrian">
        <walk from="79" to="-118"/>
    </person>
    <person id="ped123" depart="615.00" type="pedestrian">
        <walk from="-459" to="-214"/>
    </person>
    <person id="ped124" depart="620.00" type="pedestrian">
        <walk from="53" to="-461"/>
    </person>
    <person id="ped125" depart="625.00" type="pedestrian">
        <walk from="-348" to="-415"/>
    </person>
    <person id="ped126" depart="630.00" type="pedestrian">
        <walk from="-122" to="127"/>
    </person>
    <person id="ped127" depart="635.00" type="pedestrian">
        <walk from="32" to="107"/>
    </person>
    <person id="ped128" depart="640.00" type="pedestrian">
        <walk from="28" to="437"/>
    </person>
    <person id="ped129" depart="645.00" type="pedestrian">
        <walk from="-353" to="318"/>
    </person>
    <person id="ped130" depart="650.00" type="pedestrian">
        <walk from="-406" to="-318"/>
    </person>
    <person id="ped131" depart="655.00" type="pedestrian">
        <walk from="-289" to="385"/>
    </person>
    <person id="ped132" depart="660.00" type="pedestrian">
        <walk from="427" to="468"/>
    </person>
    <person id="ped133" depart="665.00" type="pedestrian">
        <walk from="30" to="212"/>
    </person>
    <person id="ped134" depart="670.00" type="pedestrian">
        <walk from="40" to="-85"/>
    </person>
    <person id="ped135" depart="675.00" type="pedestrian">
        <walk from="-376" to="381"/>
    </person>
    <person id="ped136" depart="680.00" type="pedestrian">
        <walk from="-89" to="-43"/>
    </person>
    <person id="ped137" depart="685.00" type="pedestrian">
        <walk from="-53" to="-282"/>
    </person>
    <person id="ped138" depart="690.00" type="pedestrian">
        <walk from="-28" to="97"/>
    </person>
    <person id="ped139" depart="695.00" type="pedestrian">
        <walk from="-364" to="272"/>
    </person>
    <person id="ped140" depart="700.00" type="pedestrian">
        <walk from="-437" to="-53"/>
    </person>
    <person id="ped141" depart="705.00" type="pedestrian">
        <walk from="122" to="336"/>
    </person>
    <person id="ped142" depart="710.00" type="pedestrian">
        <walk from="-348" to="406"/>
    </person>
    <person id="ped143" depart="715.00" type="pedestrian">
        <walk from="32" to="377"/>
    </person>
    <person id="ped144" depart="720.00" type="pedestrian">
        <walk from="-124" to="127"/>
    </person>
    <person id="ped145" depart="725.00" type="pedestrian">
        <walk from="40" to="-372"/>
    </person>
    <person id="ped146" depart="730.00" type="pedestrian">
        <walk from="32" to="-385"/>
    </person>
    <person id="ped147" depart="735.00" type="pedestrian">
        <walk from="-461" to="-20"/>
    </person>
    <person id="ped148" depart="740.00" type="pedestrian">
        <walk from="473" to="107"/>
    </person>
    <person id="ped149" depart="745.00" type="pedestrian">
        <walk from="473" to="129"/>
    </person>
    <person id="ped150" depart="750.00" type="pedestrian">
        <walk from="-294" to="-411"/>
    </person>
    <person id="ped151" depart="755.00" type="pedestrian">
        <walk from="340" to="423"/>
    </person>
    <person id="ped152" depart="760.00" type="pedestrian">
        <walk from="120" to="272"/>
    </person>
    <person id="ped153" depart="765.00" type="pedestrian">
        <walk from="-268" to="36"/>
    </person>
    <person id="ped154" depart="770.00" type="pedestrian">
        <walk from="-393" to="376"/>
    </person>
    <person id="ped155" depart="775.00" type="pedestrian">
        <walk from="126" to="-372"/>
    </person>
    <person id="ped156" depart="780.00" type="pedestrian">
        <walk from="89" to="-406"/>
    </person>
    <person id="ped157" depart="785.00" type="pedestrian">
        <walk from="-36" to="415"/>
    </person>
    <person id="ped158" depart="790.00" type="pedestrian">
        <walk from="15" to="287"/>
    </person>
    <person id="ped159" depart="795.00" type="pedestrian">
        <walk from="-385" to="-120"/>
    </person>
    <person id="ped160" depart="800.00" type="pedestrian">
        <walk from="-107" to="385"/>
    </person>
    <person id="ped161" depart="805.00" type="pedestrian">
        <walk from="-97" to="122"/>
    </person>
    <person id="ped162" depart="810.00" type="pedestrian">
        <walk from="49" to="28"/>
    </person>
    <person id="ped163" depart="815.00" type="pedestrian">
        <walk from="-85" to="20"/>
    </person>
    <person id="ped164" depart="820.00" type="pedestrian">
        <walk from="-406" to="-105"/>
    </person>
    <person id="ped165" depart="825.00" type="pedestrian">
        <walk from="-406" to="-53"/>
    </person>
    <person id="ped166" depart="830.00" type="pedestrian">
        <walk from="-125" to="-468"/>
    </person>
    <person id="ped167" depart="835.00" type="pedestrian">
        <walk from="-50" to="415"/>
    </person>
    <person id="ped168" depart="840.00" type="pedestrian">
        <walk from="-351" to="-28"/>
    </person>
    <person id="ped169" depart="845.00" type="pedestrian">
        <walk from="-364" to="-85"/>
    </person>
    <person id="ped170" depart="850.00" type="pedestrian">
        <walk from="214.104.38" to="272"/>
    </person>
    <person id="ped171" depart="855.00" type="pedestrian">
        <walk from="-43" to="427"/>
    </person>
    <person id="ped172" depart="860.00" type="pedestrian">
        <walk from="-364" to="381"/>
    </person>
    <person id="ped173" depart="865.00" type="pedestrian">
        <walk from="-353" to="122"/>
    </person>
    <person id="ped174" depart="870.00" type="pedestrian">
        <walk from="-30" to="427"/>
    </person>
    <person id="ped175" depart="875.00" type="pedestrian">
        <walk from="117" to="473"/>
    </person>
    <person id="ped176" depart="880.00" type="pedestrian">
        <walk from="-364" to="-103"/>
    </person>
    <person id="ped177" depart="885.00" type="pedestrian">
        <walk from="97" to="11"/>
    </person>
    <person id="ped178" depart="890.00" type="pedestrian">
        <walk from="-415" to="461"/>
    </person>
    <person id="ped179" depart="895.00" type="pedestrian">
        <walk from="36" to="289"/>
    </person>
    <person id="ped180" depart="900.00" type="pedestrian">
        <walk from="-36" to="-127"/>
    </person>
    <person id="ped181" depart="905.00" type="pedestrian">
        <walk from="-427" to="-407"/>
    </person>
    <person id="ped182" depart="910.00" type="pedestrian">
        <walk from="387" to="291"/>
    </person>
    <person id="ped183" depart="915.00" type="pedestrian">
        <walk from="-461" to="-85"/>
    </person>
    <person id="ped184" depart="920.00" type="pedestrian">
        <walk from="372" to="105"/>
    </person>
    <person id="ped185" depart="925.00" type="pedestrian">
        <walk from="-34" to="268"/>
    </person>
    <person id="ped186" depart="930.00" type="pedestrian">
        <walk from="122" to="-423"/>
    </person>
    <person id="ped187" depart="935.00" type="pedestrian">
        <walk from="85" to="-28.123.91"/>
    </person>
    <person id="ped188" depart="940.00" type="pedestrian">
        <walk from="-449" to="-124"/>
    </person>
    <person id="ped189" depart="945.00" type="pedestrian">
        <walk from="406" to="-335"/>
    </person>
    <person id="ped190" depart="950.00" type="pedestrian">
        <walk from="-53" to="318"/>
    </person>
    <person id="ped191" depart="955.00" type="pedestrian">
        <walk from="-348" to="-50"/>
    </person>
    <person id="ped192" depart="960.00" type="pedestrian">
        <walk from="-364" to="-370"/>
    </person>
    <person id="ped193" depart="965.00" type="pedestrian">
        <walk from="-411" to="120"/>
    </person>
    <person id="ped194" depart="970.00" type="pedestrian">
        <walk from="211" to="-406"/>
    </person>
    <person id="ped195" depart="975.00" type="pedestrian">
        <walk from="459" to="-372"/>
    </person>
    <person id="ped196" depart="980.00" type="pedestrian">
        <walk from="-53" to="-3"/>
    </person>
    <person id="ped197" depart="985.00" type="pedestrian">
        <walk from="-214" to="36"/>
    </person>
    <person id="ped198" depart="990.00" type="pedestrian">
        <walk from="455" to="-124"/>
    </person>
    <person id="ped199" depart="995.00" type="pedestrian">
        <walk from="406" to="-97"/>
    </person>
    <person id="ped200" depart="1000.00" type="pedestrian">
        <walk from="-377" to="-272"/>
    </person>
    <person id="ped201" depart="1005.00" type="pedestrian">
        <walk from="120" to="-122"/>
    </person>
    <person id="ped202" depart="1010.00" type="pedestrian">
        <walk from="-340" to="107"/>
    </person>
    <person id="ped203" depart="1015.00" type="pedestrian">
        <walk from="18" to="49"/>
    </person>
    <person id="ped204" depart="1020.00" type="pedestrian">
        <walk from="459" to="28"/>
    </person>
    <person id="ped205" depart="1025.00" type="pedestrian">
        <walk from="-53" to="461"/>
    </person>
    <person id="ped206" depart="1030.00" type="pedestrian">
        <walk from="-437" to="385"/>
    </person>
    <person id="ped207" depart="1035.00" type="pedestrian">
        <walk from="214" to="-427"/>
    </person>
    <person id="ped208" depart="1040.00" type="pedestrian">
        <walk from="-287" to="-120"/>
    </person>
    <person id="ped209" depart="1045.00" type="pedestrian">
        <walk from="385" to="427"/>
    </person>
    <person id="ped210" depart="1050.00" type="pedestrian">
        <walk from="-32" to="-437.79.96"/>
    </person>
    <person id="ped211" depart="1055.00" type="pedestrian">
        <walk from="351" to="-97"/>
    </person>
    <person id="ped212" depart="1060.00" type="pedestrian">
        <walk from="-473" to="-125"/>
    </person>
    <person id="ped213" depart="1065.00" type="pedestrian">
        <walk from="18" to="376"/>
    </person>
    <person id="ped214" depart="1070.00" type="pedestrian">
        <walk from="-126" to="-335"/>
    </person>
    <person id="ped215" depart="1075.00" type="pedestrian">
        <walk from="-268" to="107"/>
    </person>
    <person id="ped216" depart="1080.00" type="pedestrian">
        <walk from="36" to="-459"/>
    </person>
    <person id="ped217" depart="1085.00" type="pedestrian">
        <walk from="401" to="103"/>
    </person>
    <person id="ped218" depart="1090.00" type="pedestrian">
        <walk from="-348" to="30"/>
    </person>
    <person id="ped219" depart="1095.00" type="pedestrian">
        <walk from="-272" to="321"/>
    </person>
    <person id="ped220" depart="1100.00" type="pedestrian">
        <walk from="335" to="-79"/>
    </person>
    <person id="ped221" depart="1105.00" type="pedestrian">
        <walk from="291" to="-437"/>
    </person>
    <person id="ped222" depart="1110.00" type="pedestrian">
        <walk from="-212" to="-393"/>
    </person>
    <person id="ped223" depart="1115.00" type="pedestrian">
        <walk from="-126" to="107"/>
    </person>
    <person id="ped224" depart="1120.00" type="pedestrian">
        <walk from="-411" to="-335"/>
    </person>
    <person id="ped225" depart="1125.00" type="pedestrian">
        <walk from="411" to="-103"/>
    </person>
    <person id="ped226" depart="1130.00" type="pedestrian">
        <walk from="-79" to="-351"/>
    </person>
    <person id="ped227" depart="1135.00" type="pedestrian">
        <walk from="-336" to="427"/>
    </person>
    <person id="ped228" depart="1140.00" type="pedestrian">
        <walk from="287" to="-36"/>
    </person>
    <person id="ped229" depart="1145.00" type="pedestrian">
        <walk from="127" to="-272"/>
    </person>
    <person id="ped230" depart="1150.00" type="pedestrian">
        <walk from="-351" to="-459"/>
    </person>
    <person id="ped231" depart="1155.00" type="pedestrian">
        <walk from="212" to="-50"/>
    </person>
    <person id="ped232" depart="1160.00" type="pedestrian">
        <walk from="287" to="-336"/>
    </person>
    <person id="ped233" depart="1165.00" type="pedestrian">
        <walk from="294" to="-427"/>
    </person>
    <person id="ped234" depart="1170.00" type="pedestrian">
        <walk from="49" to="415"/>
    </person>
    <person id="ped235" depart="1175.00" type="pedestrian">
        <walk from="-11.48.63" to="-406"/>
    </person>
    <person id="ped236" depart="1180.00" type="pedestrian">
        <walk from="346" to="85"/>
    </person>
    <person id="ped237" depart="1185.00" type="pedestrian">
        <walk from="-459" to="423"/>
    </person>
    <person id="ped238" depart="1190.00" type="pedestrian">
        <walk from="-287" to="372"/>
    </person>
    <person id="ped239" depart="1195.00" type="pedestrian">
        <walk from="-294" to="124"/>
    </person>
    <person id="ped240" depart="1200.00" type="pedestrian">
        <walk from="32" to="-336"/>
    </person>
    <person id="ped241" depart="1205.00" type="pedestrian">
        <walk from="-372" to="-406"/>
    </person>
    <person id="ped242" depart="1210.00" type="pedestrian">
        <walk from="-107" to="-402"/>
    </person>
    <person id="ped243" depart="1215.00" type="pedestrian">
        <walk from="124.79.81" to="-468"/>
    </person>
    <person id="ped244" depart="1220.00" type="pedestrian">
        <walk from="17" to="473"/>
    </person>
    <person id="ped245" depart="1225.00" type="pedestrian">
        <walk from="377" to="126"/>
    </person>
    <person id="ped246" depart="1230.00" type="pedestrian">
        <walk from="-364" to="28"/>
    </person>
    <person id="ped247" depart="1235.00" type="pedestrian">
        <walk from="20" to="377"/>
    </person>
    <person id="ped248" depart="1240.00" type="pedestrian">
        <walk from="-377" to="455"/>
    </person>
    <person id="ped249" depart="1245.00" type="pedestrian">
        <walk from="-272" to="49"/>
    </person>
    <person id="ped250" depart="1250.00" type="pedestrian">
        <walk from="353" to="-411"/>
    </person>
    <person id="ped251" depart="1255.00" type="pedestrian">
        <walk from="-411" to="-127"/>
    </person>
    <person id="ped252" depart="1260.00" type="pedestrian">
        <walk from="376" to="97"/>
    </person>
    <person id="ped253" depart="1265.00" type="pedestrian">
        <walk from="-376" to="107"/>
    </person>
    <person id="ped254" depart="1270.00" type="pedestrian">
        <walk from="-32" to="268.98.71"/>
    </person>
    <person id="ped255" depart="1275.00" type="pedestrian">
        <walk from="-126" to="43"/>
    </person>
    <person id="ped256" depart="1280.00" type="pedestrian">
        <walk from="270" to="-336"/>
    </person>
    <person id="ped257" depart="1285.00" type="pedestrian">
        <walk from="-122" to="-36"/>
    </person>
    <person id="ped258" depart="1290.00" type="pedestrian">
        <walk from="370" to="-124"/>
    </person>
    <person id="ped259" depart="1295.00" type="pedestrian">
        <walk from="351" to="212"/>
    </person>
    <person id="ped260" depart="1300.00" type="pedestrian">
        <walk from="372" to="-393"/>
    </person>
    <person id="ped261" depart="1305.00" type="pedestrian">
        <walk from="122" to="-461"/>
    </person>
    <person id="ped262" depart="1310.00" type="pedestrian">
        <walk from="-393" to="-318"/>
    </person>
    <person id="ped263" depart="1315.00" type="pedestrian">
        <walk from="126" to="-20"/>
    </person>
    <person id="ped264" depart="1320.00" type="pedestrian">
        <walk from="3" to="126"/>
    </person>
    <person id="ped265" depart="1325.00" type="pedestrian">
        <walk from="-427" to="18"/>
    </person>
    <person id="ped266" depart="1330.00" type="pedestrian">
        <walk from="211" to="-415"/>
    </person>
    <person id="ped267" depart="1335.00" type="pedestrian">
        <walk from="272" to="353"/>
    </person>
    <person id="ped268" depart="1340.00" type="pedestrian">
        <walk from="-381" to="411"/>
    </person>
    <person id="ped269" depart="1345.00" type="pedestrian">
        <walk from="50" to="-294"/>
    </person>
    <person id="ped270" depart="1350.00" type="pedestrian">
        <walk from="118" to="-406"/>
    </person>
    <person id="ped271" depart="1355.00" type="pedestrian">
        <walk from="122" to="-36"/>
    </person>
    <person id="ped272" depart="1360.00" type="pedestrian">
        <walk from="28" to="-407"/>
    </person>
    <person id="ped273" depart="1365.00" type="pedestrian">
        <walk from="335" to="353"/>
    </person>
    <person id="ped274" depart="1370.00" type="pedestrian">
        <walk from="364" to="-122.126.48"/>
    </person>
    <person id="ped275" depart="1375.00" type="pedestrian">
        <walk from="118" to="28"/>
    </person>
    <person id="ped276" depart="1380.00" type="pedestrian">
        <walk from="-406" to="-455"/>
    </person>
    <person id="ped277" depart="1385.00" type="pedestrian">
        <walk from="-3" to="-50"/>
    </person>
    <person id="ped278" depart="1390.00" type="pedestrian">
        <walk from="126" to="-270"/>
    </person>
    <person id="ped279" depart="1395.00" type="pedestrian">
        <walk from="15" to="-348"/>
    </person>
    <person id="ped280" depart="1400.00" type="pedestrian">
        <walk from="335" to="105"/>
    </person>
    <person id="ped281" depart="1405.00" type="pedestrian">
        <walk from="-387" to="287.66.84"/>
    </person>
    <person id="ped282" depart="1410.00" type="pedestrian">
        <walk from="-449" to="-468"/>
    </person>
    <person id="ped283" depart="1415.00" type="pedestrian">
        <walk from="-335.35.39" to="-415"/>
    </person>
    <person id="ped284" depart="1420.00" type="pedestrian">
        <walk from="117" to="36"/>
    </person>
    <person id="ped285" depart="1425.00" type="pedestrian">
        <walk from="473" to="-437"/>
    </person>
    <person id="ped286" depart="1430.00" type="pedestrian">
        <walk from="-97" to="-427"/>
    </person>
    <person id="ped287" depart="1435.00" type="pedestrian">
        <walk from="122" to="-43"/>
    </person>
    <person id="ped288" depart="1440.00" type="pedestrian">
        <walk from="-105" to="270"/>
    </person>
    <person id="ped289" depart="1445.00" type="pedestrian">
        <walk from="-11" to="211"/>
    </person>
    <person id="ped290" depart="1450.00" type="pedestrian">
        <walk from="402" to="-50"/>
    </person>
    <person id="ped291" depart="1455.00" type="pedestrian">
        <walk from="-211" to="-473"/>
    </person>
    <person id="ped292" depart="1460.00" type="pedestrian">
        <walk from="-89" to="-351"/>
    </person>
    <person id="ped293" depart="1465.00" type="pedestrian">
        <walk from="437" to="212"/>
    </person>
    <person id="ped294" depart="1470.00" type="pedestrian">
        <walk from="-385" to="351"/>
    </person>
    <person id="ped295" depart="1475.00" type="pedestrian">
        <walk from="-268" to="370"/>
    </person>
    <person id="ped296" depart="1480.00" type="pedestrian">
        <walk from="-423" to="-105"/>
    </person>
    <person id="ped297" depart="1485.00" type="pedestrian">
        <walk from="-118" to="-50"/>
    </person>
    <person id="ped298" depart="1490.00" type="pedestrian">
        <walk from="340" to="461"/>
    </person>
    <person id="ped299" depart="1495.00" type="pedestrian">
        <walk from="-212" to="-393"/>
    </person>
    <person id="ped300" depart="1500.00" type="pedestrian">
        <walk from="-351" to="103"/>
    </person>
    <person id="ped301" depart="1505.00" type="pedestrian">
        <walk from="-437" to="125"/>
    </person>
    <person id="ped302" depart="1510.00" type="pedestrian">
        <walk from="-3" to="126"/>
    </person>
    <person id="ped303" depart="1515.00" type="pedestrian">
        <walk from="468" to="-402"/>
    </person>
    <person id="ped304" depart="1520.00" type="pedestrian">
        <walk from="-107" to="321"/>
    </person>
    <person id="ped305" depart="1525.00" type="pedestrian">
        <walk from="-376" to="-427"/>
    </person>
    <person id="ped306" depart="1530.00" type="pedestrian">
        <walk from="129" to="-353"/>
    </person>
    <person id="ped307" depart="1535.00" type="pedestrian">
        <walk from="-385" to="-336"/>
    </person>
    <person id="ped308" depart="1540.00" type="pedestrian">
        <walk from="-473" to="-427"/>
    </person>
    <person id="ped309" depart="1545.00" type="pedestrian">
        <walk from="-385" to="-53"/>
    </person>
    <person id="ped310" depart="1550.00" type="pedestrian">
        <walk from="97" to="124"/>
    </person>
    <person id="ped311" depart="1555.00" type="pedestrian">
        <walk from="381" to="372"/>
    </person>
    <person id="ped312" depart="1560.00" type="pedestrian">
        <walk from="-449" to="-118"/>
    </person>
    <person id="ped313" depart="1565.00" type="pedestrian">
        <walk from="40" to="461"/>
    </person>
    <person id="ped314" depart="1570.00" type="pedestrian">
        <walk from="351" to="336"/>
    </person>
    <person id="ped315" depart="1575.00" type="pedestrian">
        <walk from="-364" to="468"/>
    </person>
    <person id="ped316" depart="1580.00" type="pedestrian">
        <walk from="-118" to="321"/>
    </person>
    <person id="ped317" depart="1585.00" type="pedestrian">
        <walk from="340" to="-387"/>
    </person>
    <person id="ped318" depart="1590.00" type="pedestrian">
        <walk from="411" to="127"/>
    </person>
    <person id="ped319" depart="1595.00" type="pedestrian">
        <walk from="-393.82.77" to="473"/>
    </person>
    <person id="ped320" depart="1600.00" type="pedestrian">
        <walk from="-272" to="268"/>
    </person>
    <person id="ped321" depart="1605.00" type="pedestrian">
        <walk from="-437" to="18"/>
    </person>
    <person id="ped322" depart="1610.00" type="pedestrian">
        <walk from="415" to="126"/>
    </person>
    <person id="ped323" depart="1615.00" type="pedestrian">
        <walk from="473" to="-53"/>
    </person>
    <person id="ped324" depart="1620.00" type="pedestrian">
        <walk from="-272" to="36"/>
    </person>
    <person id="ped325" depart="1625.00" type="pedestrian">
        <walk from="351" to="126"/>
    </person>
    <person id="ped326" depart="1630.00" type="pedestrian">
        <walk from="468" to="50"/>
    </person>
    <person id="ped327" depart="1635.00" type="pedestrian">
        <walk from="-372" to="-120.105.28"/>
    </person>
    <person id="ped328" depart="1640.00" type="pedestrian">
        <walk from="20" to="214.104.38"/>
    </person>
    <person id="ped329" depart="1645.00" type="pedestrian">
        <walk from="364" to="-3"/>
    </person>
    <person id="ped330" depart="1650.00" type="pedestrian">
        <walk from="34" to="-43"/>
    </person>
    <person id="ped331" depart="1655.00" type="pedestrian">
        <walk from="348" to="-122"/>
    </person>
    <person id="ped332" depart="1660.00" type="pedestrian">
        <walk from="-362" to="427"/>
    </person>
    <person id="ped333" depart="1665.00" type="pedestrian">
        <walk from="-126" to="372"/>
    </person>
    <person id="ped334" depart="1670.00" type="pedestrian">
        <walk from="50" to="-124.79.81"/>
    </person>
    <person id="ped335" depart="1675.00" type="pedestrian">
        <walk from="376" to="-423"/>
    </person>
    <person id="ped336" depart="1680.00" type="pedestrian">
        <walk from="-32" to="-28"/>
    </person>
    <person id="ped337" depart="1685.00" type="pedestrian">
        <walk from="-124" to="32"/>
    </person>
    <person id="ped338" depart="1690.00" type="pedestrian">
        <walk from="468" to="-107"/>
    </person>
    <person id="ped339" depart="1695.00" type="pedestrian">
        <walk from="107" to="362"/>
    </person>
    <person id="ped340" depart="1700.00" type="pedestrian">
        <walk from="-32" to="-15"/>
    </person>
    <person id="ped341" depart="1705.00" type="pedestrian">
        <walk from="-459" to="-20"/>
    </person>
    <person id="ped342" depart="1710.00" type="pedestrian">
        <walk from="-214" to="-362"/>
    </person>
    <person id="ped343" depart="1715.00" type="pedestrian">
        <walk from="-455" to="-459"/>
    </person>
    <person id="ped344" depart="1720.00" type="pedestrian">
        <walk from="34" to="-103"/>
    </person>
    <person id="ped345" depart="1725.00" type="pedestrian">
        <walk from="122" to="-211"/>
    </person>
    <person id="ped346" depart="1730.00" type="pedestrian">
        <walk from="-97" to="18"/>
    </person>
    <person id="ped347" depart="1735.00" type="pedestrian">
        <walk from="-272" to="-127"/>
    </person>
    <person id="ped348" depart="1740.00" type="pedestrian">
        <walk from="-364" to="294"/>
    </person>
    <person id="ped349" depart="1745.00" type="pedestrian">
        <walk from="125" to="-291"/>
    </person>
    <person id="ped350" depart="1750.00" type="pedestrian">
        <walk from="-449" to="36"/>
    </person>
    <person id="ped351" depart="1755.00" type="pedestrian">
        <walk from="43" to="340"/>
    </person>
    <person id="ped352" depart="1760.00" type="pedestrian">
        <walk from="-85" to="-15"/>
    </person>
    <person id="ped353" depart="1765.00" type="pedestrian">
        <walk from="49" to="346"/>
    </person>
    <person id="ped354" depart="1770.00" type="pedestrian">
        <walk from="-122" to="372"/>
    </person>
    <person id="ped355" depart="1775.00" type="pedestrian">
        <walk from="427" to="28"/>
    </person>
    <person id="ped356" depart="1780.00" type="pedestrian">
        <walk from="97" to="-449"/>
    </person>
    <person id="ped357" depart="1785.00" type="pedestrian">
        <walk from="-340" to="-18"/>
    </person>
    <person id="ped358" depart="1790.00" type="pedestrian">
        <walk from="-272" to="-53"/>
    </person>
    <person id="ped359" depart="1795.00" type="pedestrian">
        <walk from="-376" to="50"/>
    </person>
</routes>
