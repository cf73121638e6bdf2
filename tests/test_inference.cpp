// The learned models' inference: the engine's fp32 and int8 outputs against
// libtorch on the same weights, in the sweep too; the weights' errors; what
// each model declares it reads. The fixture: tests/learned_fixture.h.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>
#include <fstream>

#include "tests/learned_fixture.h"
#include "trajrobust/batch.h"
#include "trajrobust/error.h"
#include "trajrobust/raster.h"
#include "trajrobust/rasterizer.h"
#include "trajrobust/scene_context.h"

namespace trajrobust {
namespace {

using learned_tests::Learned;

// Engine fp32 against libtorch fp32: relative to the size of the prediction.
constexpr float kEngineVsTorchRelative = 1e-4f;

void expect_engine_matches_torch(const std::string& model, const std::string& weights, const char* perturbation) {
  ModelOptions eng{weights, Backend::kEngine}, ref{weights, Backend::kTorch};
  const auto a = make_predictor(model, eng), b = make_predictor(model, ref);
  BatchReader reader(list_shards({weights + "/../val"}), 8);
  AgentBatch batch(8);
  ASSERT_TRUE(reader.next(batch));
  ModelInput in(8);
  build_model_input(batch, parse_perturbation(perturbation), 0, in);
  Prediction pa(8, a->modes()), pb(8, b->modes());
  a->predict(in, pa);
  b->predict(in, pb);
  float max_rel = 0;
  for (int s = 0; s < batch.size(); ++s)
    for (int m = 0; m < a->modes(); ++m)
      for (int k = 0; k < kFutureSteps; ++k) {
        const std::size_t i = pa.at(s, m) + k;
        const float scale = 1.f + std::max(std::abs(pb.x[i]), std::abs(pb.y[i]));
        max_rel = std::max({max_rel, std::abs(pa.x[i] - pb.x[i]) / scale, std::abs(pa.y[i] - pb.y[i]) / scale});
      }
  EXPECT_LT(max_rel, kEngineVsTorchRelative) << model << " / " << perturbation;
  for (int s = 0; s < batch.size(); ++s)
    for (int m = 0; m < a->modes(); ++m)
      EXPECT_NEAR(pa.prob[static_cast<std::size_t>(s) * a->modes() + m], pb.prob[static_cast<std::size_t>(s) * a->modes() + m], 1e-5f);
}

TEST_F(Learned, LstmEngineEqualsTorch) {
  const std::string w = random_weights("lstm");
  for (const char* p : {"original", "late_detection", "noisy_heading", "observation_dropout:p=1"})
    expect_engine_matches_torch("lstm", w, p);
}

TEST_F(Learned, MotionCnnEngineEqualsTorch) {
  const std::string w = random_weights("motioncnn");
  for (const char* p : {"original", "missing_road", "noisy_heading", "agent_removal:fraction=1"})
    expect_engine_matches_torch("motioncnn", w, p);
}

TEST_F(Learned, MultipathEngineEqualsTorch) {
  for (const char* model : {"multipath", "multipath_ens"}) {
    const std::string w = random_weights(model);
    for (const char* p : {"original", "missing_road", "late_detection", "agent_removal:fraction=1"})
      expect_engine_matches_torch(model, w, p);
  }
}

// The int8 MultiPath++ runs a batch's targets through each layer together; each
// target's prediction keeps the bytes it has when it is the batch's only one.
TEST_F(Learned, Int8MultipathBatchesTargetsWithTheBytesOfOneAtATime) {
  BatchReader reader(list_shards({dir_->file("train")}), 32);
  AgentBatch batch(32);
  ASSERT_TRUE(reader.next(batch));
  for (const char* model : {"multipath", "multipath_ens"}) {
    const auto p = make_predictor(model, {default_weights_dir(), Backend::kEngine, Precision::kInt8, {}});
    for (const char* pert : {"original", "missing_road", "late_detection"}) {
      ModelInput in(32);
      build_model_input(batch, parse_perturbation(pert), 0, in);
      Prediction all(32, p->modes());
      p->predict(in, all);
      int compared = 0;
      for (int s = 0; s < batch.size(); ++s) {
        if (!in.observed(s)) continue;
        ModelInput one = in;
        for (int o = 0; o < batch.size(); ++o)
          if (o != s) one.last_observed[static_cast<std::size_t>(o)] = -1;
        Prediction alone(32, p->modes());
        p->predict(one, alone);
        for (int m = 0; m < p->modes(); ++m) {
          for (int k = 0; k < kFutureSteps; ++k) {
            const std::size_t i = all.at(s, m) + k;
            ASSERT_EQ(all.x[i], alone.x[i]) << model << " " << pert << " slot " << s;
            ASSERT_EQ(all.y[i], alone.y[i]) << model << " " << pert << " slot " << s;
          }
          const std::size_t pi = static_cast<std::size_t>(s) * p->modes() + m;
          ASSERT_EQ(all.prob[pi], alone.prob[pi]) << model << " " << pert << " slot " << s;
        }
        ++compared;
      }
      EXPECT_GT(compared, 8) << model << " " << pert;
    }
  }
}

TEST_F(Learned, SweepRunsEveryModelOnBothBackends) {
  std::string w;
  for (const char* m : {"lstm", "motioncnn", "multipath", "multipath_ens"}) w = random_weights(m);
  const std::string common = "sweep --data " + dir_->file("val") + " --weights " + w +
                             " --models cv,lstm,motioncnn,multipath,multipath_ens --no-plots --quiet "
                             "--perturbations original,missing_road,late_detection,noisy_heading --out ";
  auto r = testing::run_cli(common + dir_->file("run_engine") + " --precision fp32");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = testing::run_cli(common + dir_->file("run_torch") + " --backend torch");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto load = [](const std::string& p) {
    std::ifstream f(p);
    return nlohmann::json::parse(f);
  };
  const auto a = load(dir_->file("run_engine") + "/summary.json"), b = load(dir_->file("run_torch") + "/summary.json");
  ASSERT_EQ(a["results"].size(), 5u * 4u);
  for (std::size_t i = 0; i < a["results"].size(); ++i) {
    const auto& x = a["results"][i];
    EXPECT_NEAR(x["min_ade"].get<double>(), b["results"][i]["min_ade"].get<double>(), 1e-3 * (1 + x["min_ade"].get<double>()))
        << x["model"] << " " << x["perturbation"];
    const bool uses = x["model_uses_perturbed_input"].get<bool>();
    if (x["model"] == "lstm" && x["perturbation"] == "missing_road") {
      EXPECT_FALSE(uses);
    }
    if (x["model"] == "motioncnn" && x["perturbation"] == "missing_road") {
      EXPECT_TRUE(uses);
    }
  }
  std::ifstream t(dir_->file("run_engine") + "/table.md");
  const std::string table((std::istreambuf_iterator<char>(t)), std::istreambuf_iterator<char>());
  EXPECT_NE(table.find("| multipath_ens |"), std::string::npos) << table;
  // A weights folder without the model's file is a one-line error naming it.
  r = testing::run_cli("sweep --data " + dir_->file("val") + " --weights " + dir_->file("val") + " --models lstm --out " +
                       dir_->file("x") + " --quiet");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("lstm.int8.safetensors: no int8 weights"), std::string::npos) << r.err;
  r = testing::run_cli("sweep --data " + dir_->file("val") + " --weights " + dir_->file("val") + " --models lstm --precision fp32 --out " +
                       dir_->file("x") + " --quiet");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("lstm.safetensors: cannot open"), std::string::npos) << r.err;
}

// int8: every model quantised (on the training split), swept by default at
// int8, close to fp32 on the same weights, the same bytes on 1 and 2 threads.
TEST_F(Learned, QuantisedModelsSweepCloseToFp32AndDeterministic) {
  std::string w;
  const char* models[] = {"lstm", "motioncnn", "multipath", "multipath_ens"};
  for (const char* m : models) w = random_weights(m);
  for (const char* m : models) {
    const auto q = testing::run_cli(std::string("quantize --model ") + m + " --weights " + w + "/" + m + ".safetensors --data " +
                                    dir_->file("train") + " --agents 64 --out " + w + "/" + m + ".int8.safetensors");
    ASSERT_EQ(q.exit_code, 0) << m << ": " << q.err;
  }
  const std::string common = "sweep --data " + dir_->file("val") + " --weights " + w +
                             " --models lstm,motioncnn,multipath,multipath_ens --no-plots --quiet "
                             "--perturbations original,missing_road,late_detection,noisy_heading --out ";
  for (const char* run : {"q_fp32", "q_int8_1", "q_int8_2"}) {
    std::string extra = std::string(run) == "q_fp32" ? " --precision fp32" : (std::string(run) == "q_int8_1" ? " --threads 1" : " --threads 2");
    const auto r = testing::run_cli(common + dir_->file(run) + extra);
    ASSERT_EQ(r.exit_code, 0) << run << ": " << r.err;
  }
  const auto read = [](const std::string& p) {
    std::ifstream f(p, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  };
  EXPECT_EQ(read(dir_->file("q_int8_1") + "/per_trajectory.csv"), read(dir_->file("q_int8_2") + "/per_trajectory.csv"));
  EXPECT_EQ(read(dir_->file("q_int8_1") + "/summary.json"), read(dir_->file("q_int8_2") + "/summary.json"));
  const auto a = nlohmann::json::parse(read(dir_->file("q_fp32") + "/summary.json"));
  const auto b = nlohmann::json::parse(read(dir_->file("q_int8_1") + "/summary.json"));
  EXPECT_EQ(b["config"]["precision"], "int8");
  ASSERT_EQ(a["results"].size(), b["results"].size());
  // Random, untrained weights and 20 calibration scenes: looser than the 1% the shipped models meet.
  constexpr double kInt8VsFp32Relative = 0.03;
  for (std::size_t i = 0; i < a["results"].size(); ++i) {
    const double x = a["results"][i]["min_ade"].get<double>(), y = b["results"][i]["min_ade"].get<double>();
    EXPECT_NEAR(y, x, kInt8VsFp32Relative * x) << a["results"][i]["model"] << " " << a["results"][i]["perturbation"];
  }
  // Nonsense combinations are one-line errors naming the flag.
  for (const std::string bad : {" --precision fp16", " --precision int8 --backend torch"}) {
    const auto r = testing::run_cli(common + dir_->file("q_bad") + bad);
    EXPECT_EQ(r.exit_code, bad.find("fp16") != std::string::npos ? 2 : 1) << bad;
    EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
    EXPECT_NE(r.err.find("--precision"), std::string::npos) << r.err;
  }
  // A damaged int8 file (a NaN activation scale) is a one-line error naming it.
  {
    TensorFile bad = read_safetensors(w + "/lstm.int8.safetensors");
    for (auto& [name, t] : bad.tensors)
      if (name.size() > 12 && name.compare(name.size() - 12, 12, ".input_range") == 0) reinterpret_cast<float*>(t.data.data())[0] = NAN;
    const std::string dir = dir_->file("bad_int8");
    std::filesystem::create_directories(dir);
    write_safetensors(dir + "/lstm.int8.safetensors", bad);
    const auto r = testing::run_cli("sweep --data " + dir_->file("val") + " --weights " + dir + " --models lstm --quiet --out " + dir_->file("q_bad2"));
    EXPECT_EQ(r.exit_code, 1);
    EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
    EXPECT_NE(r.err.find("lstm.int8.safetensors"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("input_range"), std::string::npos) << r.err;
  }
  // Quantising is deterministic; an int8 file or another model's weights are refused.
  const auto again = testing::run_cli("quantize --model lstm --weights " + w + "/lstm.safetensors --data " + dir_->file("train") +
                                      " --agents 64 --out " + dir_->file("lstm_again.int8.safetensors"));
  ASSERT_EQ(again.exit_code, 0) << again.err;
  EXPECT_EQ(read(w + "/lstm.int8.safetensors"), read(dir_->file("lstm_again.int8.safetensors")));
  for (const std::string& bad : {"--model lstm --weights " + w + "/lstm.int8.safetensors", "--model motioncnn --weights " + w + "/lstm.safetensors"}) {
    const auto r = testing::run_cli("quantize " + bad + " --data " + dir_->file("train") + " --out " + dir_->file("bad.safetensors"));
    EXPECT_EQ(r.exit_code, 1) << bad;
    EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
    EXPECT_NE(r.err.find(".safetensors"), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir_->file("bad.safetensors")));
  }
  // The digit search's flags only make sense together: usage errors naming the flag.
  const std::string val = dir_->file("val");
  for (const auto& [bad, flag] : std::vector<std::pair<std::string, std::string>>{{"--digit-budget 1.5 --search-data " + val, "--digit-budget"},
                                                                                 {"--digit-budget 0.01", "--search-data"},
                                                                                 {"--search-data " + val, "--search-data"},
                                                                                 {"--search-agents 64", "--search-agents"},
                                                                                 {"--one-digit nowhere", "--one-digit"}}) {
    const auto r = testing::run_cli("quantize --model lstm --weights " + w + "/lstm.safetensors --data " + dir_->file("train") + " --agents 64 " +
                                    bad + " --out " + dir_->file("bad.safetensors"));
    EXPECT_NE(r.exit_code, 0) << bad;
    EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
    EXPECT_NE(r.err.find(flag), std::string::npos) << bad << ": " << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir_->file("bad.safetensors")));
  }
}

TEST_F(Learned, RasterFlagSwitchesMotionCnnsRasteriser) {
  const std::string w = random_weights("motioncnn");
  const std::string common = "sweep --data " + dir_->file("val") + " --weights " + w +
                             " --models motioncnn --precision fp32 --no-plots --quiet --perturbations original,noisy_heading --out ";
  std::map<std::string, nlohmann::json> runs;
  for (const char* r : {"embree", "embree-rays", "opencv", "opencv-aa"}) {
    const auto res = testing::run_cli(common + dir_->file(std::string("raster_") + r) + " --raster " + r);
    ASSERT_EQ(res.exit_code, 0) << r << ": " << res.err;
    std::ifstream f(dir_->file(std::string("raster_") + r) + "/summary.json");
    runs[r] = nlohmann::json::parse(f);
    EXPECT_EQ(runs[r]["config"]["raster"], r);
  }
  const auto ade = [&](const char* r, int i) { return runs[r]["results"][i]["min_ade"].get<double>(); };
  for (int i = 0; i < 2; ++i) {
    EXPECT_NEAR(ade("embree", i), ade("embree-rays", i), 1e-3 * ade("embree", i));
    EXPECT_NE(ade("embree", i), ade("opencv", i)) << "the flag reaches the model";
  }
  const auto bad = testing::run_cli(common + dir_->file("raster_bad") + " --raster cairo");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_EQ(testing::count_lines(bad.err), 1) << bad.err;
  EXPECT_NE(bad.err.find("--raster"), std::string::npos) << bad.err;
  EXPECT_FALSE(std::filesystem::exists(dir_->file("raster_bad") + "/summary.json"));
}

TEST_F(Learned, WeightsThatDoNotFitAreNamed) {
  const std::string w = random_weights("lstm");
  const std::string path = w + "/lstm.safetensors";
  TensorFile f = read_safetensors(path);
  f.tensors.erase("decoder.weight_hh_l2");
  f.tensors["head.bias"] = Tensor::f32({3}, {0, 0, 0});
  write_safetensors(path, f);
  try {
    make_predictor("lstm", {w, Backend::kEngine});
    FAIL() << "loaded broken weights";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(path + ": "), std::string::npos) << m;
    EXPECT_NE(m.find("missing tensor 'decoder.weight_hh_l2'"), std::string::npos) << m;
    EXPECT_NE(m.find("tensor 'head.bias' has shape [3], expected [2]"), std::string::npos) << m;
  }
  EXPECT_THROW(make_predictor("lstm", {w, Backend::kTorch}), Error);
  EXPECT_THROW(make_predictor("lstm", {dir_->file("nowhere"), Backend::kEngine}), Error);
}

}  // namespace
}  // namespace trajrobust

namespace trajrobust {
namespace {

// What each model declares it reads is true: a perturbation that touches only
// inputs a model does not read leaves its predictions bit-identical, for the
// shipped weights on the engine in both precisions (a heading perturbation of a
// model that does not read the heading moves only the frame it predicts in).
constexpr float kFrameRoundTrip = 2e-3f;  // metres: world -> agent frame -> world, 5 km from the origin
TEST(DeclaredInputs, APerturbationOfAnUnreadInputChangesNoPrediction) {
  testing::TempDir tmp;
  std::vector<Scene> scenes;
  for (uint64_t i = 0; i < 4; ++i) scenes.push_back(synth::generate_scene(21, i));
  write_shard(tmp.file("s.trs"), scenes);
  BatchReader reader({tmp.file("s.trs")}, 32);
  AgentBatch batch(32);
  ASSERT_TRUE(reader.next(batch));
  std::vector<Perturbation> perts;
  for (const auto& s : perturbation_specs()) perts.push_back(parse_perturbation(s.name));
  for (const char* extra : {"map_dropout:fraction=1", "agent_removal:fraction=1", "velocity_noise:sigma=3"})
    perts.push_back(parse_perturbation(extra));
  for (const auto& name : model_names())
    for (Precision precision : {Precision::kInt8, Precision::kFp32}) {
      const ModelOptions options{default_weights_dir(), Backend::kEngine, precision, {}};
      if (is_learned(name) && !std::filesystem::exists(weights_path(name, options))) {
        ADD_FAILURE() << "no shipped weights at " << weights_path(name, options);
        continue;
      }
      const auto model = make_predictor(name, options);
      auto predict = [&](const Perturbation& p) {
        ModelInput in(batch.capacity());
        build_model_input(batch, p, 5, in);
        Prediction out(batch.capacity(), model->modes());
        model->predict(in, out);
        return out;
      };
      const Prediction original = predict(perts.front());
      int unread = 0;
      for (const auto& p : perts) {
        if ((p.touches() & model->uses()) != 0 || p.kind == PerturbationKind::kOriginal) continue;
        ++unread;
        Prediction q = predict(p);
        const std::string what = name + " (" + std::string(precision_name(precision)) + ") under " + p.label;
        if (p.touches() & kInputTargetHeading) {
          // The heading defines the agent frame the model predicts in: compare in the world frame,
          // where only the frame's round trip differs.
          ModelInput in(batch.capacity()), in0(batch.capacity());
          build_model_input(batch, p, 5, in);
          build_model_input(batch, perts.front(), 5, in0);
          Prediction o = original;
          q.to_world(in);
          o.to_world(in0);
          for (std::size_t i = 0; i < q.x.size(); ++i) {
            ASSERT_NEAR(q.x[i], o.x[i], kFrameRoundTrip) << what;
            ASSERT_NEAR(q.y[i], o.y[i], kFrameRoundTrip) << what;
          }
          EXPECT_EQ(std::memcmp(q.prob.data(), o.prob.data(), q.prob.size() * sizeof(float)), 0) << what;
          continue;
        }
        EXPECT_EQ(std::memcmp(q.x.data(), original.x.data(), q.x.size() * sizeof(float)), 0) << what;
        EXPECT_EQ(std::memcmp(q.y.data(), original.y.data(), q.y.size() * sizeof(float)), 0) << what;
        EXPECT_EQ(std::memcmp(q.prob.data(), original.prob.data(), q.prob.size() * sizeof(float)), 0) << what;
      }
      // The LSTM and CV read no map and no other agents: three perturbations at least leave them alone.
      if (name == "lstm" || name == "cv") {
        EXPECT_GE(unread, 3) << name;
      }
    }
}

}  // namespace
}  // namespace trajrobust
