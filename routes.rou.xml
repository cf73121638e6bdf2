<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-13 18:29:16.300949 by randomTrips.py UNKNOWN
<configuration>
    <end value="120"/>
    <net-file value="/tmp/exp/sumods/work/rand.net.xml"/>
    <period value="8.0"/>
    <seed value="12"/>
    <output-trip-file value="/tmp/exp/sumods/work/rand.bikes.xml"/>
    <prefix value="bike"/>
    <validate value="True"/>
    <vehicle-class value="bicycle"/>
</configuration>
-->

<!-- generated on 2026-12-13 18:29:16 by Eclipse SUMO duarouter Version 1.15.0
<configuration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/duarouterConfiguration.xsd">

    <input>
        <net-file value="/tmp/exp/sumods/work/rand.net.xml"/>
        <route-files value="/tmp/exp/sumods/work/rand.bikes.xml"/>
    </input>

    <output>
        <output-file value="routes.rou.xml"/>
        <alternatives-output value="NUL"/>
    </output>

    <time>
        <begin value="0"/>
        <end value="120"/>
    </time>

    <report>
        <no-warnings value="true"/>
        <ignore-errors value="true"/>
        <no-step-log value="true"/>
    </report>

</configuration>
-->

<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="bike_bicycle" vClass="bicycle"/>
    <vehicle id="bike0" type="bike_bicycle" depart="0.00">
        <route edges="-70 -17 11 37 46 57 99 153"/>
    </vehicle>
    <vehicle id="bike1" type="bike_bicycle" depart="8.00">
        <route edges="1322 1513 -1408 -87 101 -116 -74 72 115 192 1319 1503 -1503"/>
    </vehicle>
    <vehicle id="bike2" type="bike_bicycle" depart="16.00">
        <route edges="-105 109 161 -973 -703"/>
    </vehicle>
    <vehicle id="bike3" type="bike_bicycle" depart="24.00">
        <route edges="-1582 -1511 -1319 -192 -115 -72 -3 11 -58 60 105 -314 314"/>
    </vehicle>
    <vehicle id="bike4" type="bike_bicycle" depart="32.00">
        <route edges="1488 -1515 -1368 -87 101 -116 -74 72 115 192 1319 1507"/>
    </vehicle>
    <vehicle id="bike5" type="bike_bicycle" depart="40.00">
        <route edges="-99 87 1408 1535"/>
    </vehicle>
    <vehicle id="bike6" type="bike_bicycle" depart="48.00">
        <route edges="-1488 -87 101"/>
    </vehicle>
    <vehicle id="bike7" type="bike_bicycle" depart="56.00">
        <route edges="-1503 -1319 -192 -115 -72 -3 11 -58 60 109 689"/>
    </vehicle>
    <vehicle id="bike8" type="bike_bicycle" depart="64.00">
        <route edges="-122 116 -101 -57 53 78 151 360"/>
    </vehicle>
    <vehicle id="bike9" type="bike_bicycle" depart="72.00">
        <route edges="-1289 -689 -109 -60 58 -11 3 72 115 192 1319 1503 1552"/>
    </vehicle>
    <vehicle id="bike10" type="bike_bicycle" depart="80.00">
        <route edges="-192 -115 -72 -3 11 37 46 53 78 -78"/>
    </vehicle>
    <vehicle id="bike11" type="bike_bicycle" depart="88.00">
        <route edges="314 -105 109 -109"/>
    </vehicle>
    <vehicle id="bike12" type="bike_bicycle" depart="96.00">
        <route edges="-123 -76 -53 -46 -37 -11 17 70"/>
    </vehicle>
    <vehicle id="bike13" type="bike_bicycle" depart="104.00">
        <route edges="-74 72 115 192 1319 -1319"/>
    </vehicle>
    <vehicle id="bike14" type="bike_bicycle" depart="112.00">
        <route edges="973 -161 -109 -60 58 -11 3 74"/>
    </vehicle>
</routes>
