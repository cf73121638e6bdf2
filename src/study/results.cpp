#include "src/study/results.h"

#include <cmath>
#include <fstream>
#include <sstream>

#include "trajrobust/error.h"

namespace trajrobust::study {

bool EvalResult::has(const std::string& model, const std::string& perturbation) const {
  return cells.count({model, perturbation}) != 0;
}

const nlohmann::json& EvalResult::at(const std::string& model, const std::string& perturbation) const {
  const auto it = cells.find({model, perturbation});
  if (it == cells.end()) throw Error(dir + "/summary.json: no result for " + model + " under " + perturbation);
  return it->second;
}

double EvalResult::number(const std::string& model, const std::string& perturbation, const char* field) const {
  const auto& v = at(model, perturbation)[field];
  return v.is_number() ? v.get<double>() : std::nan("");
}

EvalResult load_eval(const std::string& dir) {
  EvalResult r;
  r.dir = dir;
  const std::string path = dir + "/summary.json";
  std::ifstream f(path);
  if (!f) throw Error(path + ": cannot open");
  const auto j = nlohmann::json::parse(f, nullptr, false);
  if (j.is_discarded() || !j.contains("results") || !j["results"].is_array()) throw Error(path + ": not a sweep summary");
  for (const auto& e : j["results"]) r.cells[{e.at("model").get<std::string>(), e.at("perturbation").get<std::string>()}] = e;
  return r;
}

std::vector<TrajectoryValue> load_trajectories(const std::string& dir, const std::string& model,
                                               const std::string& perturbation) {
  const std::string path = dir + "/per_trajectory.csv";
  std::ifstream f(path);
  if (!f) throw Error(path + ": cannot open");
  std::string line;
  if (!std::getline(f, line) || line.rfind("model,perturbation,scenario_id,agent_id,agent_type,scored,min_ade,min_ade_original", 0) != 0)
    throw Error(path + ": not a per-trajectory table (unexpected header)");
  const std::string prefix = model + "," + perturbation + ",";
  std::vector<TrajectoryValue> out;
  std::size_t row = 1;
  while (std::getline(f, line)) {
    ++row;
    if (line.compare(0, prefix.size(), prefix) != 0) {
      if (!out.empty()) break;  // rows are grouped by (model, perturbation)
      continue;
    }
    std::vector<std::string> c;
    std::stringstream ss(line);
    for (std::string x; std::getline(ss, x, ',');) c.push_back(x);
    if (c.size() < 8) throw Error(path + ": row " + std::to_string(row) + ": too few fields");
    if (c[5] != "1") continue;
    try {
      out.push_back({c[2], std::stoi(c[3]), c[4], std::stod(c[6]), std::stod(c[7])});
    } catch (const std::exception&) {
      throw Error(path + ": row " + std::to_string(row) + ": bad number");
    }
  }
  return out;
}

}  // namespace trajrobust::study
