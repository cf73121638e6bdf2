// `trajrobust score`: Waymo-format predictions scored with the sweep's
// metrics, every bad submission named, and the full loop of an external
// model: export -> tools/external_cv.py -> score.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <random>
#include <set>
#include <nlohmann/json.hpp>
#include <sstream>

#include "datasets/synthetic/generator.h"
#include "datasets/womd/protowire.h"
#include "datasets/womd/submission.h"
#include "tests/submission_util.h"
#include "tests/test_util.h"
#include "trajrobust/csv.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/export.h"
#include "trajrobust/score.h"
#include "trajrobust/shard.h"

namespace trajrobust {
namespace {

namespace fs = std::filesystem;
using testing::encode_submission;
using testing::shifted_truth;
using testing::truths;
using womd::ObjectPrediction;
using womd::PredictedTrajectory;
using womd::ScenarioPrediction;

void write(const std::string& path, const std::string& bytes) { std::ofstream(path, std::ios::binary) << bytes; }

// per_trajectory.csv's min_ade of the scored rows of (model, perturbation), by (scenario, agent).
std::map<std::pair<std::string, int>, double> min_ades(const std::string& run, const std::string& model, const std::string& pert,
                                                       const char* column = "min_ade") {
  std::ifstream f(run + "/per_trajectory.csv");
  CsvReader csv(f, run + "/per_trajectory.csv");
  const std::size_t cm = csv.column("model"), cp = csv.column("perturbation"), cs = csv.column("scenario_id"),
                    ca = csv.column("agent_id"), cv = csv.column(column), cok = csv.column("scored");
  std::map<std::pair<std::string, int>, double> out;
  std::vector<std::string> row;
  while (csv.next(row))
    if (row[cm] == model && row[cp] == pert && row[cok] == "1") out[{row[cs], std::stoi(row[ca])}] = std::stod(row[cv]);
  return out;
}

class Score : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    DatasetWriteOptions opt;
    opt.scenes_per_shard = 3;
    write_dataset(dir_->file("data"), 7, [](uint64_t i) { return synth::generate_scene(43, i); }, opt);
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  static std::string data() { return dir_->file("data"); }
  static testing::TempDir* dir_;
};
testing::TempDir* Score::dir_ = nullptr;

// Predictions at a known distance from the truth: minADE is that distance on
// the 2 Hz and on the 10 Hz form, whatever the less confident second mode does.
TEST_F(Score, KnownOffsetsGiveTheirMinAdeOnBothForms) {
  write(dir_->file("o16.bin"), encode_submission(shifted_truth(data(), 0.f, 16)));
  write(dir_->file("s16.bin"), encode_submission(shifted_truth(data(), 1.5f, 16)));
  write(dir_->file("s80.bin"), encode_submission(shifted_truth(data(), 2.f, 80)));
  const std::string run = dir_->file("known");
  const auto r = testing::run_cli("score --quiet --no-plots --data " + data() + " --model mine --out " + run + " --predictions original=" +
                                  dir_->file("o16.bin") + ",late_detection=" + dir_->file("s16.bin") + ",noisy_heading=" +
                                  dir_->file("s80.bin"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto t = truths(data());
  const auto orig = min_ades(run, "mine", "original"), late = min_ades(run, "mine", "late_detection"),
             heading = min_ades(run, "mine", "noisy_heading");
  ASSERT_GT(orig.size(), 5u);
  for (const auto& [key, v] : orig) {
    EXPECT_NEAR(v, 0.0, 1e-4) << key.first << " " << key.second;
    EXPECT_NEAR(late.at(key), 1.5, 1e-4);
    EXPECT_NEAR(heading.at(key), 2.0, 1e-4);
  }
  std::ifstream s(run + "/summary.json");
  const auto summary = nlohmann::json::parse(s);
  EXPECT_EQ(summary["config"]["models"][0], "mine");
  EXPECT_EQ(summary["config"]["perturbations"][0], "original");
}

TEST_F(Score, CheckListsEveryProblemWithItsScenarioAndObject) {
  auto subs = shifted_truth(data(), 0.f, 16);
  ASSERT_GE(subs.size(), 4u);
  const std::string dropped = subs[0].scenario_id;
  subs.erase(subs.begin());                                   // a missing scenario
  const int lost = subs[0].objects.back().object_id;
  subs[0].objects.pop_back();                                 // a predicted object missing
  subs[1].objects.push_back(subs[1].objects.front());         // a duplicate prediction
  subs[1].objects.back().object_id = 987654;                  // ... made into an object not to predict
  subs[1].objects.push_back(subs[1].objects.front());         // a duplicate
  subs[2].objects[0].trajectories[0].x.pop_back();            // wrong number of points
  subs[2].objects[0].trajectories[0].y.pop_back();
  const int nan_object = subs[3].objects[0].object_id;
  subs[3].objects[0].trajectories[0].y[3] = std::nanf("");    // NaN
  write(dir_->file("bad.bin"), encode_submission(subs));
  const auto r = testing::run_cli("score --check --data " + data() + " --model mine --predictions original=" + dir_->file("bad.bin"));
  EXPECT_EQ(r.exit_code, 1);
  const std::string f = dir_->file("bad.bin");
  for (const std::string& expect : std::vector<std::string>{f + ": scenario " + dropped + ": missing", "object " + std::to_string(lost) + ": a track to predict with no prediction",
        "object 987654: not in tracks_to_predict", ": predicted twice", "a trajectory of 15 points; expected 16",
        "object " + std::to_string(nan_object) + ": a non-finite coordinate at point 3"})
    EXPECT_NE(r.out.find(expect), std::string::npos) << expect << "\n" << r.out;
  // Without --check: one line naming the first problem, and no outputs.
  const auto one = testing::run_cli("score --no-plots --data " + data() + " --model mine --out " + dir_->file("bad_run") +
                                    " --predictions original=" + f);
  EXPECT_NE(one.exit_code, 0);
  EXPECT_EQ(testing::count_lines(one.err), 1) << one.err;
  EXPECT_NE(one.err.find(f + ": scenario "), std::string::npos) << one.err;
  EXPECT_FALSE(fs::exists(dir_->file("bad_run") + "/summary.json"));
}

TEST_F(Score, AllowMissingScoresWhatIsThereAndSaysHowMuchWasMissing) {
  auto subs = shifted_truth(data(), 0.5f, 16);
  const std::size_t dropped = subs.front().objects.size();
  const std::string gone = subs.front().scenario_id;
  subs.erase(subs.begin());
  write(dir_->file("part.bin"), encode_submission(subs));
  const std::string run = dir_->file("part");
  const auto strict = testing::run_cli("score --no-plots --data " + data() + " --model m --out " + run + " --predictions original=" +
                                       dir_->file("part.bin"));
  EXPECT_NE(strict.exit_code, 0);
  EXPECT_NE(strict.err.find("missing"), std::string::npos) << strict.err;
  const auto r = testing::run_cli("score --no-plots --allow-missing --data " + data() + " --model m --out " + run +
                                  " --predictions original=" + dir_->file("part.bin"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("(" + std::to_string(dropped) + " without a prediction"), std::string::npos) << r.out;
  const auto scored = min_ades(run, "m", "original");
  EXPECT_GT(scored.size(), 0u);
  for (const auto& [key, v] : scored) {
    EXPECT_NE(key.first, gone) << "a track of the missing scenario was scored";
    EXPECT_NEAR(v, 0.5, 1e-4);
  }
}

TEST_F(Score, SubmissionShardsAFolderAGlobAndATarGzReadAlike) {
  auto subs = shifted_truth(data(), 1.f, 16);
  const std::string folder = dir_->file("shards");
  fs::create_directories(folder);
  for (std::size_t i = 0; i < subs.size(); ++i)
    write(folder + "/part-" + std::to_string(i) + ".bin", encode_submission({subs[i]}));
  const auto tar = testing::run_command("tar -czf " + dir_->file("sub.tar.gz") + " -C " + folder + " .");
  ASSERT_EQ(tar.exit_code, 0) << tar.err;
  std::map<std::string, std::map<std::pair<std::string, int>, double>> results;
  for (const std::string& path : {folder, folder + "/part-*.bin", dir_->file("sub.tar.gz")}) {
    const std::string run = dir_->file("forms_" + std::to_string(results.size()));
    const auto r = testing::run_cli("score --quiet --no-plots --data " + data() + " --model m --out " + run + " --predictions 'original=" +
                                    path + "'");
    ASSERT_EQ(r.exit_code, 0) << path << ": " << r.err;
    results[path] = min_ades(run, "m", "original");
  }
  for (const auto& [path, v] : results) EXPECT_EQ(v, results.begin()->second) << path;
  write(dir_->file("junk.tar.gz"), "not gzip at all");
  const auto bad = testing::run_cli("score --no-plots --data " + data() + " --model m --out " + dir_->file("junk") +
                                    " --predictions original=" + dir_->file("junk.tar.gz"));
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_EQ(testing::count_lines(bad.err), 1) << bad.err;
  EXPECT_NE(bad.err.find(dir_->file("junk.tar.gz")), std::string::npos) << bad.err;
}

TEST_F(Score, BadFlagsAndCorruptFilesGetOneLine) {
  write(dir_->file("corrupt.bin"), std::string("\x0a\xff\xff\xff\xff\x0f", 6));
  const std::string base = "score --no-plots --data " + data() + " --model m --out " + dir_->file("flags");
  for (const auto& [args, expect] : std::vector<std::pair<std::string, std::string>>{
           {base + " --predictions " + dir_->file("corrupt.bin"), "LABEL=PATH"},
           {base + " --predictions late_detection=" + dir_->file("corrupt.bin"), "original=PATH"},
           {base + " --predictions original=" + dir_->file("corrupt.bin"), dir_->file("corrupt.bin")},
           {base + " --predictions original=" + dir_->file("nowhere.bin"), "nowhere.bin"},
           {base + " --predictions bogus=" + dir_->file("corrupt.bin"), "bogus"},
           {"score --no-plots --data " + data() + " --out x --predictions original=y", "--model"}}) {
    const auto r = testing::run_cli(args);
    EXPECT_NE(r.exit_code, 0) << args;
    EXPECT_EQ(testing::count_lines(r.err), 1) << args << "\n" << r.err;
    EXPECT_NE(r.err.find(expect), std::string::npos) << args << "\n" << r.err;
  }
}

// Predictions with several modes of varied errors and confidences, so every
// Waymo metric (mAP's global ranking included) has something to rank.
std::vector<ScenarioPrediction> varied_predictions(const std::string& data, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> offset(-4.f, 4.f), conf(0.f, 1.f);
  std::map<std::string, ScenarioPrediction> by_scenario;
  for (const auto& [key, t] : truths(data)) {
    auto& sp = by_scenario[key.first];
    sp.scenario_id = key.first;
    ObjectPrediction o;
    o.object_id = key.second;
    const int modes = 1 + static_cast<int>(rng() % 6);
    for (int m = 0; m < modes; ++m) {
      PredictedTrajectory tr;
      tr.confidence = m == 1 ? o.trajectories[0].confidence : conf(rng);  // a tie, too
      const float dx = offset(rng), dy = offset(rng) * 0.3f;
      for (int i = 0; i < 16; ++i) {
        const int step = 15 + 5 * i;
        tr.x.push_back(t.x[step] + dx * static_cast<float>(i + 1) / 16);
        tr.y.push_back(t.y[step] + dy * static_cast<float>(i + 1) / 16);
      }
      o.trajectories.push_back(tr);
    }
    sp.objects.push_back(o);
  }
  std::vector<ScenarioPrediction> out;
  for (auto& [id, sp] : by_scenario) out.push_back(sp);
  return out;
}

// Waymo's metrics are accumulated over the whole dataset and computed once at
// the end (mAP ranks every object's confidences together), so no output
// depends on how the targets are batched or in which order shards arrive.
// (Waymo's users who computed mAP per batch got 0.07 against the server's 0.44.)
TEST_F(Score, WaymoMetricsAreTheSameInOneBatchOrMany) {
  write(dir_->file("v_orig.bin"), encode_submission(varied_predictions(data(), 1)));
  write(dir_->file("v_late.bin"), encode_submission(varied_predictions(data(), 2)));
  ScoreConfig cfg;
  cfg.shards = list_shards({data()});
  cfg.model = "mine";
  cfg.predictions = {{parse_perturbation("original"), dir_->file("v_orig.bin")},
                     {parse_perturbation("late_detection"), dir_->file("v_late.bin")}};
  cfg.batch_size = 1024;  // every target of the data in one batch
  const std::string one = run_score(cfg).reducer.render(describe_score(cfg)).summary_json;
  const auto summary = nlohmann::json::parse(one);
  const auto& w = summary["results"][0]["waymo"];
  const auto& veh = w["by_object_type"]["vehicle"]["8s"];
  ASSERT_GT(veh["objects"].get<int>(), 5);
  EXPECT_GT(veh["map"].get<double>(), 0.0);
  EXPECT_LT(veh["map"].get<double>(), 1.0);
  EXPECT_GE(veh["soft_map"].get<double>(), veh["map"].get<double>()) << "soft mAP only drops false positives";
  EXPECT_TRUE(w["overall"]["overlap_rate"].is_number());
  for (const int batch : {1, 4, 64}) {
    cfg.batch_size = batch;
    EXPECT_EQ(run_score(cfg).reducer.render(describe_score(cfg)).summary_json, one) << "batch " << batch;
  }
  // Shards scored separately, in reverse order, each with its own scenarios' predictions, and merged.
  const auto shards = cfg.shards;
  ASSERT_GT(shards.size(), 1u);
  const auto all_orig = varied_predictions(data(), 1), all_late = varied_predictions(data(), 2);
  std::optional<Reducer> merged;
  for (std::size_t i = shards.size(); i-- > 0;) {
    std::set<std::string> ids;
    const auto sh = Shard::open(shards[i]);
    for (uint32_t sc = 0; sc < sh->num_scenes(); ++sc) ids.insert(std::string(sh->scene(sc).scenario_id()));
    auto only = [&](const std::vector<ScenarioPrediction>& all) {
      std::vector<ScenarioPrediction> out;
      for (const auto& sp : all)
        if (ids.count(sp.scenario_id)) out.push_back(sp);
      return out;
    };
    const std::string o = dir_->file("v_orig_" + std::to_string(i) + ".bin"), l = dir_->file("v_late_" + std::to_string(i) + ".bin");
    write(o, encode_submission(only(all_orig)));
    write(l, encode_submission(only(all_late)));
    ScoreConfig part = cfg;
    part.shards = {shards[i]};
    part.predictions[0].path = o;
    part.predictions[1].path = l;
    auto r = run_score(part).reducer;
    if (merged) merged->merge(r);
    else merged.emplace(std::move(r));
  }
  EXPECT_EQ(merged->render(describe_score(cfg)).summary_json, one);
}

// The full loop of an external model: export -> tools/external_cv.py (Waymo's
// schema, python3-protobuf) -> score. Its per-trajectory minADE equals the
// direct computation, and like constant velocity it does not see the road.
TEST_F(Score, ExternalConstantVelocityThroughExportAndScore) {
  const std::string protos = std::string(TRAJROBUST_SOURCE_DIR) + "/../shared/womd-protos";
  if (!fs::exists(protos)) GTEST_SKIP() << "Waymo's .proto files are not here (" << protos << "): ../shared is absent on this machine";
  ExportOptions o;
  o.data = data();
  o.shards = list_shards({data()});
  o.perturbations = parse_perturbation_list("original,missing_road,late_detection");
  o.out = dir_->file("ext");
  export_dataset(o);
  std::string predictions;
  for (const auto& p : o.perturbations) {
    const std::string sub = dir_->file("ext_" + p.label + ".bin");
    const auto r = testing::run_command("/usr/bin/python3 " + std::string(TRAJROBUST_SOURCE_DIR) + "/tools/external_cv.py --in " + o.out +
                                        "/" + p.label + " --out " + sub + " --protos " + protos);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    predictions += (predictions.empty() ? "" : ",") + p.label + "=" + sub;
  }
  const std::string run = dir_->file("ext_run");
  const auto r = testing::run_cli("score --quiet --no-plots --data " + data() + " --model external_cv --out " + run +
                                  " --predictions " + predictions);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto orig = min_ades(run, "external_cv", "original");
  const auto road = min_ades(run, "external_cv", "missing_road", "delta");
  ASSERT_GT(orig.size(), 5u);
  for (const auto& [key, d] : road) EXPECT_EQ(d, 0.0) << key.first << " " << key.second << ": the road changed a CV prediction";
  // Direct: CV from the last two valid observed positions, scored at the valid 2 Hz steps.
  for (const auto& path : list_shards({data()})) {
    const auto sh = Shard::open(path);
    for (uint32_t s = 0; s < sh->num_scenes(); ++s) {
      const Scene scene = sh->materialize(s);
      for (const auto& t : scene.agents) {
        if (!t.predict) continue;
        std::vector<int> seen;
        for (int k = 0; k <= kCurrentStep; ++k)
          if (t.valid[k]) seen.push_back(k);
        double sum = 0;
        int n = 0;
        for (int step = 15; step < kSteps; step += 5) n += t.valid[step];
        const auto it = orig.find({scene.scenario_id, t.id});
        if (seen.empty() || n == 0) {
          EXPECT_EQ(it, orig.end()) << "an unscorable track was scored";
          continue;
        }
        ASSERT_NE(it, orig.end()) << scene.scenario_id << " " << t.id;
        const int last = seen.back();
        double vx = 0, vy = 0;
        if (seen.size() > 1) {
          const int prev = seen[seen.size() - 2];
          const double dt = scene.timestamps[last] - scene.timestamps[prev];
          vx = (t.x[last] - t.x[prev]) / dt, vy = (t.y[last] - t.y[prev]) / dt;
        }
        for (int step = 15; step < kSteps; step += 5) {
          if (!t.valid[step]) continue;
          const double dt = scene.timestamps[step] - scene.timestamps[last];
          sum += std::hypot(t.x[last] + vx * dt - t.x[step], t.y[last] + vy * dt - t.y[step]);
        }
        EXPECT_NEAR(it->second, sum / n, 1e-3) << scene.scenario_id << " " << t.id;
      }
    }
  }
}

}  // namespace
}  // namespace trajrobust
