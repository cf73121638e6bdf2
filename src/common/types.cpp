#include "trajrobust/types.h"

#include <array>

namespace trajrobust {

namespace {
constexpr std::array<std::string_view, kAgentTypeCount> kAgentTypeNames = {"unset", "vehicle", "pedestrian",
                                                                          "cyclist", "other"};
constexpr std::array<std::string_view, kMapKindCount> kMapKindNames = {
    "lane", "road_line", "road_edge", "crosswalk", "speed_bump", "stop_sign", "driveway"};
}  // namespace

std::string_view agent_type_name(AgentType t) {
  const auto i = static_cast<std::size_t>(t);
  return i < kAgentTypeNames.size() ? kAgentTypeNames[i] : std::string_view("invalid");
}

std::string_view map_kind_name(MapKind k) {
  const auto i = static_cast<std::size_t>(k);
  return i < kMapKindNames.size() ? kMapKindNames[i] : std::string_view("invalid");
}

std::optional<AgentType> parse_agent_type(std::string_view name) {
  for (std::size_t i = 0; i < kAgentTypeNames.size(); ++i)
    if (kAgentTypeNames[i] == name) return static_cast<AgentType>(i);
  return std::nullopt;
}

}  // namespace trajrobust
