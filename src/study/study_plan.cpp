// The study's protocol per scale: one place for every number it runs with.
#include <cmath>
#include <cstdio>

#include "trajrobust/error.h"
#include "trajrobust/study.h"

namespace trajrobust {

StudyScale parse_study_scale(const std::string& text) {
  if (text == "small") return StudyScale::kSmall;
  if (text == "default") return StudyScale::kDefault;
  if (text == "full") return StudyScale::kFull;
  throw Error("--scale: '" + text + "' is not small, default or full");
}

std::string_view study_scale_name(StudyScale scale) {
  switch (scale) {
    case StudyScale::kSmall: return "small";
    case StudyScale::kDefault: return "default";
    case StudyScale::kFull: return "full";
  }
  return "?";
}

std::vector<Perturbation> SeverityCurve::perturbations() const {
  std::vector<Perturbation> out;
  for (double v : levels) {
    char text[96];
    std::snprintf(text, sizeof text, "%s:%s=%.10g", base.c_str(), parameter.c_str(), v);
    out.push_back(parse_perturbation(text, "severity"));
  }
  return out;
}

StudyPlan make_study_plan(StudyScale scale) {
  StudyPlan p;
  p.scale = scale;
  p.learned = {"lstm", "motioncnn", "multipath"};
  for (const auto& s : kStudyPerturbations)
    if (s.label != "original") p.study.push_back(parse_perturbation(s.label));
  // Perturbations no model is retrained on: how far retraining on one carries to others.
  for (const char* name : {"position_noise:sigma=1", "observation_dropout:p=0.5", "map_dropout:fraction=0.5"})
    p.unseen.push_back(parse_perturbation(name));
  p.ratio_perturbation = parse_perturbation("noisy_heading");
  const bool small = scale == StudyScale::kSmall;
  // Severity levels; the small scale keeps each curve's end points and one level between.
  p.severity = {
      {"heading_offset", "noisy_heading", "deg", "heading offset (degrees)",
       small ? std::vector<double>{0, 90, 180} : std::vector<double>{0, 5, 10, 20, 45, 90, 135, 180}},
      {"history_length", "history_length", "k", "observations kept",
       small ? std::vector<double>{1, 5, 11} : std::vector<double>{1, 2, 3, 5, 8, 11}},
      {"position_noise", "position_noise", "sigma", "position noise σ (m)",
       small ? std::vector<double>{0, 0.5, 2} : std::vector<double>{0, 0.1, 0.25, 0.5, 1, 2}},
      {"map_dropout", "map_dropout", "fraction", "share of map features removed",
       small ? std::vector<double>{0, 0.5, 1} : std::vector<double>{0, 0.25, 0.5, 0.75, 1}},
      {"observation_dropout", "observation_dropout", "p", "probability a past observation is dropped",
       small ? std::vector<double>{0, 0.5, 1} : std::vector<double>{0, 0.2, 0.4, 0.6, 0.8, 1}},
  };
  switch (scale) {
    case StudyScale::kSmall:
      p.epochs = {{"lstm", 1}, {"motioncnn", 1}, {"multipath", 1}};
      p.calibration_agents = 64;
      p.ratios = {0, 0.5, 1};
      break;
    case StudyScale::kDefault:
      // Sized so the whole protocol (3 base models, 8 retrained ones, 3 for the
      // ratio sweep), twice over for the two seeds, runs in under an hour on 2
      // cores (docs/study.md). Twice issue 18's starting 3 / 1 / 6, spending
      // what faster training saved.
      p.epochs = {{"lstm", 6}, {"motioncnn", 2}, {"multipath", 12}};
      // Two training seeds, so the findings are decided with the spread of
      // training in their intervals (issue 19); the hour holds two since
      // training became faster (docs/study.md, "Measured").
      p.seeds = 2;
      p.calibration_agents = 256;
      p.ratios = {0, 0.1, 0.25, 0.5, 1};
      break;
    case StudyScale::kFull:
      p.epochs = {{"lstm", 0}, {"motioncnn", 0}, {"multipath", 0}};  // the architectures' recipes
      p.calibration_agents = 512;
      p.ratios = {0, 0.1, 0.25, 0.5, 0.75, 1};
      break;
  }
  return p;
}

}  // namespace trajrobust
