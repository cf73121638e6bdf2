// `trajrobust reproduce`: the study end to end at the small scale, resumability,
// bad flags, and the findings decided from the numbers.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "src/study/uncertainty.h"
#include "test_util.h"
#include "trajrobust/error.h"
#include "trajrobust/study.h"

namespace trajrobust {
namespace {

using testing::run_cli;
using testing::TempDir;

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// The study's Tables 1 and 2 (share improved and cross-perturbation cells made up).
StudyNumbers study_like() {
  StudyNumbers n;
  n.models = {"cv", "lstm", "motioncnn", "multipath"};
  n.perturbations = {"missing_road", "late_detection", "noisy_heading"};
  auto put = [&](const std::string& m, const std::string& p, double orig, double pert, double share, bool uses = true) {
    n.base[{m, p}] = {pert, orig, share, uses};
  };
  for (const auto& m : n.models) put(m, "original", 0, 0, 0);
  n.base[{"cv", "original"}] = {8.83, 8.83, 0, true};
  n.base[{"lstm", "original"}] = {5.16, 5.16, 0, true};
  n.base[{"motioncnn", "original"}] = {1.39, 1.39, 0, true};
  n.base[{"multipath", "original"}] = {1.34, 1.34, 0, true};
  put("cv", "missing_road", 8.83, 8.83, 0, false);
  put("cv", "late_detection", 8.83, 8.83, 0, false);
  put("cv", "noisy_heading", 8.83, 8.83, 0, false);
  put("lstm", "missing_road", 5.16, 5.16, 0, false);
  put("lstm", "late_detection", 5.16, 9.44, 0.2);
  put("lstm", "noisy_heading", 5.16, 23.45, 0.05);
  put("motioncnn", "missing_road", 1.39, 2.93, 0.3);
  put("motioncnn", "late_detection", 1.39, 3.96, 0.2);
  put("motioncnn", "noisy_heading", 1.39, 18.74, 0.02);
  put("multipath", "missing_road", 1.34, 2.30, 0.3);
  put("multipath", "late_detection", 1.34, 2.49, 0.2);
  put("multipath", "noisy_heading", 1.34, 20.70, 0.02);
  auto ret = [&](const std::string& m, const std::string& trained, double orig, double pert) {
    n.retrained[{m, trained, "original"}] = {orig, orig, 0, true};
    n.retrained[{m, trained, trained}] = {pert, orig, 0.4, true};
    n.retrained_share_better[{m, trained}] = 0.5;
  };
  ret("lstm", "late_detection", 5.17, 9.37);
  ret("lstm", "noisy_heading", 5.39, 6.30);
  ret("motioncnn", "missing_road", 1.35, 1.59);
  ret("motioncnn", "late_detection", 1.34, 1.75);
  ret("motioncnn", "noisy_heading", 1.45, 1.46);
  ret("multipath", "missing_road", 1.56, 1.81);
  ret("multipath", "late_detection", 1.28, 2.40);
  ret("multipath", "noisy_heading", 1.33, 1.31);
  // Retrained on noisy heading, tested on late detection: no better than the base model.
  n.retrained[{"multipath", "noisy_heading", "late_detection"}] = {2.48, 1.33, 0.2, true};
  return n;
}

const Finding& find(const std::vector<Finding>& fs, const std::string& start) {
  for (const auto& f : fs)
    if (f.claim.rfind(start, 0) == 0) return f;
  throw std::runtime_error("no finding starting '" + start + "'");
}

TEST(StudyFindings, OnTheStudysOwnNumbers) {
  const auto fs = study_findings(study_like());
  ASSERT_GE(fs.size(), 10u);
  // The study's Table 2 itself has the two exceptions: MultiPath++ keeps its
  // late-detection degradation (+85.82% -> +87.50%) and loses 16.42% on original
  // data when retrained without the road.
  const auto& reduces = find(fs, "retraining with the perturbation reduces");
  EXPECT_FALSE(reduces.holds);
  EXPECT_NE(reduces.evidence.find("7 of 8"), std::string::npos) << reduces.evidence;
  EXPECT_NE(reduces.evidence.find("multipath/late_detection +85.8% → +87.5%"), std::string::npos) << reduces.evidence;
  const auto& keeps = find(fs, "retraining keeps the accuracy");
  EXPECT_FALSE(keeps.holds);
  EXPECT_NE(keeps.evidence.find("multipath/missing_road +16.4%"), std::string::npos) << keeps.evidence;
  for (const auto& f : fs)
    if (&f != &reduces && &f != &keeps) {
      EXPECT_TRUE(f.holds) << f.claim << ": " << f.evidence;
    }
}

TEST(StudyFindings, LaneFollowingMustBeatConstantVelocityAndLoseItWithoutTheRoad) {
  auto n = study_like();
  EXPECT_THROW(find(study_findings(n), "lane following"), std::runtime_error) << "no finding without the model";
  n.models.insert(n.models.begin() + 1, "lane_follow");
  n.base[{"lane_follow", "original"}] = {5.0, 5.0, 0, true};
  n.base[{"lane_follow", "missing_road"}] = {8.83, 5.0, 0.1, true};
  auto f = find(study_findings(n), "lane following");
  EXPECT_TRUE(f.holds) << f.evidence;
  EXPECT_NE(f.evidence.find("0.57 on original data, 1.00 without the road"), std::string::npos) << f.evidence;
  n.base[{"lane_follow", "missing_road"}].min_ade = 7.0;  // keeps an advantage without the road
  EXPECT_FALSE(find(study_findings(n), "lane following").holds);
  n.base[{"lane_follow", "missing_road"}].min_ade = 8.83;
  n.base[{"lane_follow", "original"}].min_ade = 9.0;  // no better than CV to begin with
  EXPECT_FALSE(find(study_findings(n), "lane following").holds);
  // It is no learned model: the learned models' findings read the same with it.
  EXPECT_EQ(find(study_findings(n), "under noisy heading every learned").evidence,
            find(study_findings(study_like()), "under noisy heading every learned").evidence);
}

TEST(StudyFindings, LinesFollowTheNumbers) {
  {
    auto n = study_like();
    n.base[{"cv", "late_detection"}].min_ade = 9.5;  // +7.6%: constant velocity is affected
    const auto fs = study_findings(n);
    const auto& f = find(fs, "constant velocity is unaffected");
    EXPECT_FALSE(f.holds);
    EXPECT_NE(f.evidence.find("late_detection +7.6%"), std::string::npos) << f.evidence;
  }
  {
    auto n = study_like();
    n.base[{"motioncnn", "late_detection"}].min_ade = 40;  // worse than under noisy heading
    const auto fs = study_findings(n);
    const auto& f = find(fs, "the learned models degrade most under noisy heading");
    EXPECT_FALSE(f.holds);
    EXPECT_NE(f.evidence.find("motioncnn: worst late_detection"), std::string::npos) << f.evidence;
  }
  {
    auto n = study_like();
    n.retrained[{"multipath", "late_detection", "late_detection"}].min_ade = 2.2;  // now it helps
    EXPECT_TRUE(find(study_findings(n), "retraining with the perturbation reduces").holds);
    n.retrained[{"motioncnn", "missing_road", "missing_road"}].min_ade = 3.5;  // retraining made it worse
    const auto fs = study_findings(n);
    const auto& f = find(fs, "retraining with the perturbation reduces");
    EXPECT_FALSE(f.holds);
    EXPECT_NE(f.evidence.find("7 of 8"), std::string::npos) << f.evidence;
    EXPECT_NE(f.evidence.find("motioncnn/missing_road"), std::string::npos) << f.evidence;
  }
  {
    auto n = study_like();
    for (auto& [key, cell] : n.base) cell.share_improved = 0;  // no trajectory improves
    EXPECT_FALSE(find(study_findings(n), "some trajectories get better").holds);
  }
  {
    auto n = study_like();
    // Retraining on noisy heading now also fixes late detection: robustness carries over.
    n.retrained[{"multipath", "noisy_heading", "late_detection"}] = {1.40, 1.33, 0.2, true};
    EXPECT_FALSE(find(study_findings(n), "retraining on one perturbation does not").holds);
  }
  {
    auto n = study_like();
    n.base[{"lstm", "original"}].min_ade = 1.0;  // the map-free LSTM beats the map models
    EXPECT_FALSE(find(study_findings(n), "the models that use the road").holds);
  }
}

TEST(StudyPlan, ScalesAndCurves) {
  for (auto scale : {StudyScale::kSmall, StudyScale::kDefault, StudyScale::kFull}) {
    const auto p = make_study_plan(scale);
    EXPECT_EQ(p.study.size(), 3u);
    ASSERT_EQ(p.severity.size(), 5u);
    for (const auto& c : p.severity) {
      const auto perts = c.perturbations();
      ASSERT_EQ(perts.size(), c.levels.size());
      EXPECT_EQ(perts.front().param(c.parameter), c.levels.front());
      EXPECT_EQ(perts.back().param(c.parameter), c.levels.back());
    }
    EXPECT_EQ(parse_study_scale(std::string(study_scale_name(scale))), scale);
  }
  // The default scale decides its findings over at least two training seeds (issue 19).
  EXPECT_GE(make_study_plan(StudyScale::kDefault).seeds, 2);
  EXPECT_EQ(make_study_plan(StudyScale::kSmall).seeds, 1) << "the tests' scale trains once";
  // ... and trains each base model at least twice issue 18's starting epochs (3 / 1 / 6).
  const auto epochs = make_study_plan(StudyScale::kDefault).epochs;
  EXPECT_GE(epochs.at("lstm"), 6);
  EXPECT_GE(epochs.at("motioncnn"), 2);
  EXPECT_GE(epochs.at("multipath"), 12);
  EXPECT_THROW(parse_study_scale("huge"), Error);
}

class Reproduce : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    data_ = new TempDir;
    for (auto [split, scenes, seed] : {std::tuple{"train", 12, 31}, {"val", 4, 32}, {"test", 5, 33}}) {
      const auto r = run_cli("generate --quiet --out " + data_->file(split) + " --scenes " + std::to_string(scenes) +
                             " --seed " + std::to_string(seed));
      ASSERT_EQ(r.exit_code, 0) << r.err;
    }
  }
  static void TearDownTestSuite() {
    delete data_;
    data_ = nullptr;
  }
  static TempDir* data_;
};
TempDir* Reproduce::data_ = nullptr;

TEST_F(Reproduce, SmallScaleWritesEveryTableAndFigureThenRerunsNothing) {
  TempDir run;
  const std::string out = run.file("run");
  const std::string cmd = "reproduce --quiet --scale small --data " + data_->path().string() + " --out " + out;
  auto r = run_cli(cmd);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const StudyPlan plan = make_study_plan(StudyScale::kSmall);
  std::vector<std::string> files = {"report.md", "example.json", "plan.json", "table1.csv", "table2.csv", "by_type.csv",
                                    "cross_perturbation.csv", "ratio_sweep.csv", "densities.csv", "density_stats.csv",
                                    "density_base.png", "density_retrained.png", "density_retrained_vs_base.png",
                                    "ratio_sweep.png"};
  for (const auto& c : plan.severity) {
    files.push_back("severity_" + c.name + ".csv");
    files.push_back("severity_" + c.name + ".png");
  }
  for (const auto& p : plan.study) files.push_back("example_" + p.label + ".png");
  for (const auto& f : files) {
    EXPECT_TRUE(std::filesystem::exists(out + "/" + f)) << f;
    EXPECT_GT(std::filesystem::file_size(out + "/" + f), 20u) << f;
    if (f.ends_with(".png")) {
      EXPECT_TRUE(testing::is_figure(out + "/" + f));
    }
  }
  const std::string report = slurp(out + "/report.md");
  for (const char* part : {"## Table 1", "## Table 2", "## The study's findings", "Figure 3", "Figure 4", "## By agent type",
                           "### Severity curves", "### Augmentation ratio", "not retrained on", "## Time per step",
                           "| MotionCNN |", "| MultiPath++ |", "| LSTM |"})
    EXPECT_NE(report.find(part), std::string::npos) << part;
  EXPECT_NE(report.find("**holds**"), std::string::npos);
  // Table 2: the LSTM reads no map, so it has no missing-road column of its own.
  EXPECT_NE(report.find("| LSTM | - | - | - | - |"), std::string::npos);
  // Eight retrained models (LSTM twice, the map models three times each).
  const std::string t2 = slurp(out + "/table2.csv");
  EXPECT_EQ(testing::count_lines(t2), 1 + 8 * 7) << t2;
  // The ratio sweep's points: the base model, the Table 2 model and the ones between.
  EXPECT_EQ(testing::count_lines(slurp(out + "/ratio_sweep.csv")), 1 + static_cast<int>(plan.ratios.size()));

  // A second run does no work and leaves every byte as it was.
  const std::string t1 = slurp(out + "/table1.csv");
  r = run_cli(cmd);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find(" 0 steps run"), std::string::npos) << r.out;
  EXPECT_EQ(slurp(out + "/report.md"), report);
  EXPECT_EQ(slurp(out + "/table1.csv"), t1);

  // A damaged output is made again, with what depends on it, and nothing else.
  {
    std::ofstream(out + "/eval/severity/summary.json") << "{}";
  }
  r = run_cli(cmd);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // The severity sweep again (same bytes, so the tables and figures stay), and the
  // report, whose step timings changed.
  EXPECT_NE(r.out.find(" 2 steps run"), std::string::npos) << r.out;
  EXPECT_EQ(slurp(out + "/table1.csv"), t1);

  // One thread gives the same bytes (training always runs on two libtorch threads,
  // the evaluations are thread-independent).
  const std::string one = run.file("one");
  r = run_cli("reproduce --quiet --no-plots --threads 1 --scale small --data " + data_->path().string() + " --out " + one);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* f : {"table1.csv", "table2.csv", "by_type.csv", "cross_perturbation.csv", "ratio_sweep.csv",
                        "density_stats.csv", "densities.csv", "severity_heading_offset.csv", "example.json"})
    EXPECT_EQ(slurp(one + "/" + f), slurp(out + "/" + f)) << f;

  const auto ex = nlohmann::json::parse(slurp(out + "/example.json"));
  EXPECT_EQ(ex["panels"].size(), 1 + plan.study.size() + 2 * plan.study.size());
  EXPECT_EQ(ex["panels"][0]["modes"].size(), 6u);
}

// An external model in the study: Table 1, the Figure 3 densities and the
// severity curves hold its rows; Table 2 does not, and the report says why.
TEST_F(Reproduce, AnExternalModelJoinsTable1TheDensitiesAndTheSeverityCurves) {
  const std::string protos = std::string(TRAJROBUST_SOURCE_DIR) + "/../shared/womd-protos";
  if (!std::filesystem::exists(protos))
    GTEST_SKIP() << "Waymo's .proto files are not here (" << protos << "): ../shared is absent on this machine";
  TempDir run;
  const std::string out = run.file("run");
  const std::string cmd = "reproduce --quiet --no-plots --scale small --weights " + std::string(TRAJROBUST_SOURCE_DIR) +
                          "/models --data " + data_->path().string() + " --out " + out +
                          " --external \"xcv=/usr/bin/python3 " + TRAJROBUST_SOURCE_DIR + "/tools/external_cv.py --in {in} --out {out} --protos " +
                          protos + "\"";
  auto r = run_cli(cmd);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto rows_of = [](const std::string& csv, const std::string& model) {
    std::vector<std::string> rows;
    std::istringstream in(csv);
    for (std::string line; std::getline(in, line);)
      if (line.rfind(model + ",", 0) == 0) rows.push_back(line);
    return rows;
  };
  const StudyPlan plan = make_study_plan(StudyScale::kSmall);
  const std::string t1 = slurp(out + "/table1.csv");
  EXPECT_EQ(rows_of(t1, "xcv").size(), rows_of(t1, "cv").size()) << t1;
  for (const auto& line : rows_of(t1, "xcv"))
    if (line.rfind("xcv,missing_road,", 0) == 0) {
      EXPECT_NE(line.find(",0,0,"), std::string::npos) << "CV does not see the road: " << line;
    }
  EXPECT_TRUE(rows_of(slurp(out + "/table2.csv"), "xcv").empty());
  for (const auto& c : plan.severity) EXPECT_FALSE(rows_of(slurp(out + "/severity_" + c.name + ".csv"), "xcv").empty()) << c.name;
  const std::string dens = slurp(out + "/density_stats.csv");
  EXPECT_NE(dens.find("base,xcv,late_detection"), std::string::npos) << dens;
  const std::string report = slurp(out + "/report.md");
  EXPECT_NE(report.find("| xcv |"), std::string::npos);
  EXPECT_NE(report.find("`xcv` is not in this table"), std::string::npos) << report;
  // The findings are about the study's own models: the same as without the external one.
  EXPECT_EQ(report.find("xcv", report.find("## The study's findings")), report.find("xcv", report.find("## Per-trajectory change")));
  // A rerun does nothing, and the model is not run again.
  r = run_cli(cmd);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find(" 0 steps run"), std::string::npos) << r.out;
  // A built-in model's name is refused.
  r = run_cli("reproduce --scale small --data " + data_->path().string() + " --out " + run.file("b") + " --external cv=true");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--external cv"), std::string::npos) << r.err;
}

TEST_F(Reproduce, TakesGivenWeightsAndRefusesBadInput) {
  TempDir run;
  const std::string data = data_->path().string();
  auto r = run_cli("reproduce --scale huge --data " + data + " --out " + run.file("a"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("--scale"), std::string::npos) << r.err;
  r = run_cli("reproduce --data " + run.file("none") + " --out " + run.file("a"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find(run.file("none")), std::string::npos) << r.err;
  r = run_cli("reproduce --precision int4 --data " + data + " --out " + run.file("a"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("--precision"), std::string::npos) << r.err;
  r = run_cli("reproduce --weights " + run.file("none") + " --data " + data + " --out " + run.file("a"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("--weights"), std::string::npos) << r.err;
  // A bad --example fails at the example step, after the evaluations it does not need to redo.
  r = run_cli("reproduce --quiet --no-plots --scale small --weights " + std::string(TRAJROBUST_SOURCE_DIR) +
              "/models --example nonsense --data " + data + " --out " + run.file("b"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("--example"), std::string::npos) << r.err;
  EXPECT_TRUE(std::filesystem::exists(run.file("b") + "/eval/base/summary.json"));
  // The given base weights were copied, not trained.
  EXPECT_TRUE(std::filesystem::exists(run.file("b") + "/steps/copy.base.motioncnn.json"));
  EXPECT_FALSE(std::filesystem::exists(run.file("b") + "/steps/train.base.motioncnn.json"));
}

}  // namespace
}  // namespace trajrobust

namespace trajrobust {
namespace {

// The whole study on real WOMD records: train/, val/ and test/ imported with
// import-womd from the two fixture records (3 and 8 tracks to predict).
TEST(ReproduceWomd, RunsOnAnImportedWomdFolder) {
  const std::string fixtures = std::string(TRAJROBUST_SOURCE_DIR) + "/../shared/fixtures/womd";
  const std::string scenario = fixtures + "/motion_data_one_scenario.tfrecord", example = fixtures + "/motion_data_one_example.tfrecord";
  if (!std::filesystem::exists(scenario) || !std::filesystem::exists(example))
    GTEST_SKIP() << "the real WOMD fixtures are not here (" << fixtures << "): ../shared is absent on this machine";
  TempDir dir;
  const std::string data = dir.file("womd");
  for (const auto& [split, records] : {std::pair<std::string, std::string>{"train", scenario}, {"val", example},
                                       {"test", scenario + " " + example}}) {
    const auto r = run_cli("import-womd " + records + " --quiet --out " + data + "/" + split);
    ASSERT_EQ(r.exit_code, 0) << split << ": " << r.err;
  }
  const auto r = run_cli("reproduce --quiet --no-plots --scale small --data " + data + " --out " + dir.file("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string report = slurp(dir.file("run") + "/report.md");
  EXPECT_NE(report.find("11 test trajectories"), std::string::npos) << report.substr(0, 600);
  for (const char* row : {"| CV | ", "| Lane following | ", "| LSTM | ", "| MotionCNN | ", "| MultiPath++ | "})
    EXPECT_NE(report.find(row), std::string::npos) << row;
  // The rows of the map-free models are the same whatever was trained: CV and
  // lane following on these 11 real trajectories.
  EXPECT_NE(report.find("| CV | 9.68 ["), std::string::npos);
  EXPECT_NE(report.find("| Lane following | 8.66 ["), std::string::npos);
  EXPECT_TRUE(std::filesystem::exists(dir.file("run") + "/table1.csv"));

  // Two training seeds: the first is the run above, the second trains again
  // with seed 2; a learned model's cells are the seeds' means, its range beside.
  const auto r2 = run_cli("reproduce --quiet --no-plots --scale small --seeds 2 --data " + data + " --out " + dir.file("run2"));
  ASSERT_EQ(r2.exit_code, 0) << r2.err;
  EXPECT_NE(slurp(dir.file("run2") + "/report.md").find("Spread across the 2 training seeds"), std::string::npos);
  EXPECT_NE(slurp(dir.file("run2") + "/plan.json").find("\"seeds\": 2"), std::string::npos) << "the run records its seeds";
  EXPECT_NE(slurp(dir.file("run") + "/plan.json").find("\"seeds\": 1"), std::string::npos);
  // A number of table1.csv, or of `file` (no field there is quoted): `column` of the row starting with `prefix`.
  const auto field = [&](const std::string& run, const std::string& prefix, const std::string& column,
                         const std::string& file = "table1.csv") {
    const auto split = [](const std::string& line) {
      std::vector<std::string> out;
      std::istringstream cells(line);
      for (std::string c; std::getline(cells, c, ',');) out.push_back(c);
      return out;
    };
    std::istringstream t(slurp(dir.file(run) + "/" + file));
    std::string line;
    std::getline(t, line);
    const auto head = split(line);
    const auto index = static_cast<std::size_t>(std::find(head.begin(), head.end(), column) - head.begin());
    while (std::getline(t, line))
      if (line.rfind(prefix, 0) == 0) return std::stod(split(line).at(index));
    throw std::runtime_error("no row " + prefix + " in " + run + "/" + file);
  };
  // The ratio sweep's ratios between 0 and 1 train the first seed only, so its
  // end points are the first seed's too, not the seeds' means.
  for (const char* row : {"multipath,noisy_heading,0,", "multipath,noisy_heading,1,"})
    EXPECT_EQ(field("run2", row, "min_ade_original", "ratio_sweep.csv"), field("run", row, "min_ade_original", "ratio_sweep.csv"))
        << row;
  EXPECT_NE(field("run2", "multipath,original,", "min_ade"), field("run", "multipath,original,", "min_ade"))
      << "while Table 1 has the seeds' mean";
  EXPECT_EQ(field("run2", "lstm,original,", "seeds"), 2);
  EXPECT_EQ(field("run", "lstm,original,", "seeds"), 1);
  const double lo = field("run2", "lstm,original,", "min_ade_seed_min"), hi = field("run2", "lstm,original,", "min_ade_seed_max");
  EXPECT_NEAR(field("run2", "lstm,original,", "min_ade"), (lo + hi) / 2, 1e-6);
  const double first = field("run", "lstm,original,", "min_ade");
  EXPECT_TRUE(std::abs(first - lo) < 1e-6 || std::abs(first - hi) < 1e-6) << first << " not in " << lo << ", " << hi;
  EXPECT_LT(lo, hi) << "another seed trains another model";
  EXPECT_EQ(field("run2", "cv,noisy_heading,", "min_ade"), field("run", "cv,noisy_heading,", "min_ade")) << "CV has no seeds";
  const auto bad = run_cli("reproduce --seeds 2 --weights " + std::string(TRAJROBUST_SOURCE_DIR) + "/models --data " + data +
                           " --out " + dir.file("run3"));
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("--seeds"), std::string::npos) << bad.err;
}

}  // namespace
}  // namespace trajrobust

namespace trajrobust {
namespace {

// n trajectories of CV whose perturbed minADE is the original 10 m plus `shift`
// and an alternating +-`spread`: %Delta = 10 shift % on average.
std::pair<StudyNumbers, study::TrajectorySet> cv_cells(double shift, double spread, int n = 200) {
  StudyNumbers point;
  point.models = {"cv"};
  point.perturbations = {"missing_road"};
  study::TrajectorySet set;
  study::CellValues orig, pert;
  for (int i = 0; i < n; ++i) {
    set.keys.emplace_back("s", i);
    orig.perturbed.push_back(10);
    orig.original.push_back(10);
    pert.perturbed.push_back(10 + shift + (i % 2 ? spread : -spread));
    pert.original.push_back(10);
  }
  set.base[{"cv", "original"}] = orig;
  set.base[{"cv", "missing_road"}] = pert;
  point.base[{"cv", "original"}] = {10, 10, 0, true};
  point.base[{"cv", "missing_road"}] = {10 + shift, 10, 0, true};
  return {point, set};
}

TEST(Uncertainty, IntervalsAreDeterministicPairedAndHoldTheMean) {
  auto [point, set] = cv_cells(0.03, 1.0);
  const auto a = study::bootstrap(point, set, 7), b = study::bootstrap(point, set, 7), c = study::bootstrap(point, set, 8);
  ASSERT_EQ(a.resamples, study::kResamples);
  const auto& ia = a.base.at({"cv", "missing_road"});
  EXPECT_EQ(ia.min_ade.lo, b.base.at({"cv", "missing_road"}).min_ade.lo);
  EXPECT_EQ(ia.pct_delta.hi, b.base.at({"cv", "missing_road"}).pct_delta.hi);
  EXPECT_NE(ia.min_ade.lo, c.base.at({"cv", "missing_road"}).min_ade.lo) << "another seed, other resamples";
  EXPECT_LT(ia.min_ade.lo, 10.03);
  EXPECT_GT(ia.min_ade.hi, 10.03);
  // About 1.96 standard errors (1 / sqrt(200) m) on either side.
  EXPECT_NEAR(ia.min_ade.hi - ia.min_ade.lo, 2 * 1.96 / std::sqrt(200.0), 0.05);
  // The original input is the same value everywhere: no width at all, and the Delta is paired with it.
  EXPECT_EQ(a.base.at({"cv", "original"}).min_ade.lo, 10.0);
  EXPECT_EQ(a.base.at({"cv", "original"}).min_ade.hi, 10.0);
  EXPECT_NEAR(ia.delta.lo, ia.min_ade.lo - 10, 1e-9);
  EXPECT_NEAR(ia.pct_delta.hi, 10 * (ia.min_ade.hi - 10), 1e-9);
}

TEST(Uncertainty, AFindingIsDecidedOnlyWhereTheResamplesAgree) {
  const std::string claim = "constant velocity is unaffected by every perturbation";
  const auto share_of = [&](double shift, double spread) {
    auto [point, set] = cv_cells(shift, spread);
    const auto fs = study::decided_findings(point, study::bootstrap(point, set, 3));
    for (const auto& f : fs)
      if (f.claim == claim) return f;
    throw std::runtime_error("no finding '" + claim + "'");
  };
  // Threshold: |%Delta| < 0.5%, that is a shift below 0.05 m.
  const Finding exact = share_of(0, 0), far = share_of(0.5, 0.01), near = share_of(0.045, 1.0);
  EXPECT_EQ(exact.resample_share, 1.0);
  EXPECT_EQ(exact.verdict(), Finding::Verdict::kHolds);
  EXPECT_EQ(far.resample_share, 0.0);
  EXPECT_EQ(far.verdict(), Finding::Verdict::kFails);
  EXPECT_TRUE(near.holds) << "on the numbers themselves: +0.45%";
  EXPECT_GT(near.resample_share, 0.1);
  EXPECT_LT(near.resample_share, 0.9);
  EXPECT_EQ(near.verdict(), Finding::Verdict::kUndecided) << near.resample_share;
  Finding f;
  f.holds = true;
  EXPECT_EQ(f.verdict(), Finding::Verdict::kHolds) << "not resampled: the numbers decide";
  f.resample_share = 0.975;
  EXPECT_EQ(f.verdict(), Finding::Verdict::kHolds);
  f.resample_share = 0.974;
  EXPECT_EQ(f.verdict(), Finding::Verdict::kUndecided);
  f.resample_share = 0.025;
  EXPECT_EQ(f.verdict(), Finding::Verdict::kFails);
}

TEST(Uncertainty, AFindingTheTrainingSeedsDisagreeOnIsUndecided) {
  const std::string claim = "constant velocity is unaffected by every perturbation";
  auto [point, set] = cv_cells(0, 0);
  const auto u = study::bootstrap(point, set, 3);
  const auto agreeing = cv_cells(0, 0).first, disagreeing = cv_cells(0.5, 0.01).first;  // +0% and +5%
  const auto decide = [&](const std::vector<StudyNumbers>& seeds) {
    for (const auto& f : study::decided_findings(point, u, seeds))
      if (f.claim == claim) return f;
    throw std::runtime_error("no finding '" + claim + "'");
  };
  const Finding one = decide({}), both = decide({agreeing, agreeing}), split = decide({agreeing, disagreeing});
  EXPECT_EQ(one.seeds, 0);
  EXPECT_EQ(one.verdict(), Finding::Verdict::kHolds);
  EXPECT_EQ(both.seeds, 2);
  EXPECT_EQ(both.seeds_holding, 2);
  EXPECT_EQ(both.verdict(), Finding::Verdict::kHolds);
  EXPECT_EQ(split.seeds_holding, 1);
  EXPECT_EQ(split.resample_share, 1.0) << "the resamples of the seed mean all agree";
  EXPECT_EQ(split.verdict(), Finding::Verdict::kUndecided) << "one seed says otherwise";
  Finding f;
  f.holds = false;
  f.resample_share = 0.0;
  f.seeds = 3;
  f.seeds_holding = 0;
  EXPECT_EQ(f.verdict(), Finding::Verdict::kFails);
  f.seeds_holding = 1;
  EXPECT_EQ(f.verdict(), Finding::Verdict::kUndecided);
}

TEST(Uncertainty, CellsThatScoreOtherTrajectoriesAreRefused) {
  auto [point, set] = cv_cells(0, 0);
  set.base[{"cv", "missing_road"}].perturbed.pop_back();
  EXPECT_THROW(study::bootstrap(point, set, 1), Error);
}

}  // namespace
}  // namespace trajrobust
