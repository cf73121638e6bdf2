// A small SUMO network and floating-car data written by the tests (no SUMO needed).
#pragma once

#include <sstream>
#include <string>

namespace trajrobust::testing {

// A two-way street along x with two lanes each way, a sidewalk, a signalised
// junction connector and a crossing.
inline const char* kNet = R"(<?xml version="1.0"?>
<net version="1.9">
  <location netOffset="0,0" convBoundary="0,0,200,20"/>
  <edge id="E0" from="A" to="B" priority="1">
    <lane id="E0_0" index="0" allow="pedestrian" speed="2" length="200" width="2" shape="0,-7.4 200,-7.4"/>
    <lane id="E0_1" index="1" speed="13.89" length="200" width="3.2" shape="0,-4.8 200,-4.8"/>
    <lane id="E0_2" index="2" speed="13.89" length="200" width="3.2" shape="0,-1.6 200,-1.6"/>
  </edge>
  <edge id="-E0" from="B" to="A" priority="1">
    <lane id="-E0_0" index="0" speed="13.89" length="200" width="3.2" shape="200,4.8 0,4.8"/>
    <lane id="-E0_1" index="1" speed="13.89" length="200" width="3.2" shape="200,1.6 0,1.6"/>
  </edge>
  <edge id=":B_0" function="internal">
    <lane id=":B_0_0" index="0" speed="13.89" length="10" width="3.2" shape="200,-4.8 210,-4.8"/>
  </edge>
  <edge id=":B_c0" function="crossing" crossingEdges="E0 -E0">
    <lane id=":B_c0_0" index="0" allow="pedestrian" speed="1" length="16" width="4" shape="195,-8 195,8"/>
  </edge>
  <edge id=":B_w0" function="walkingarea">
    <lane id=":B_w0_0" index="0" allow="pedestrian" speed="1" length="1" width="2" shape="196,-8 198,-8 198,-6"/>
  </edge>
  <tlLogic id="B" type="static" programID="0" offset="0">
    <phase duration="30" state="Gr"/>
    <phase duration="5" state="yr"/>
    <phase duration="25" state="rG"/>
  </tlLogic>
  <connection from="E0" to="F" fromLane="1" toLane="0" via=":B_0_0" tl="B" linkIndex="0" dir="s" state="O"/>
</net>
)";

// 100 steps at 0.1 s: a car heading east at 10 m/s (angle 90), a pedestrian
// heading north (angle 0), a cyclist heading west (angle 270).
inline std::string fcd(double step = 0.1, int steps = 100) {
  std::ostringstream o;
  o << "<?xml version=\"1.0\"?>\n<fcd-export>\n";
  for (int k = 0; k < steps; ++k) {
    const double t = k * step;
    o << "<timestep time=\"" << t << "\">\n";
    o << "  <vehicle id=\"car\" x=\"" << 20 + 10 * t << "\" y=\"-4.8\" angle=\"90.00\" type=\"DEFAULT_VEHTYPE\" speed=\"10\" pos=\"0\" lane=\"E0_1\"/>\n";
    o << "  <vehicle id=\"bike0\" x=\"" << 150 - 4 * t << "\" y=\"4.8\" angle=\"270.00\" type=\"bike_bicycle\" speed=\"4\"/>\n";
    o << "  <person id=\"ped0\" x=\"195\" y=\"" << -8 + 1.2 * t << "\" angle=\"0.00\" speed=\"1.2\" edge=\":B_c0\"/>\n";
    o << "</timestep>\n";
  }
  o << "</fcd-export>\n";
  return o.str();
}

}  // namespace trajrobust::testing
