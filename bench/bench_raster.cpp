// MotionCNN's raster: the Embree rasteriser against OpenCV (LINE_AA and the
// reference's 1-pixel lines) on maps of about 1 000, 5 000 and 20 000 road
// segments (the last: a full WOMD roadgraph), per raster and per scene
// (8 targets x 4 perturbation variants, the Embree index built once per scene),
// on 1 and 2 threads.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

#include <filesystem>
#include <random>
#include <thread>

#include "bench/bench_main.h"
#include "kernels/kernels.h"
#include "trajrobust/batch.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/perturbation.h"
#include "trajrobust/predictor.h"
#include "trajrobust/rasterizer.h"

namespace trajrobust {
namespace {

constexpr int kTargets = 8;
const char* const kVariants[] = {"original", "noisy_heading", "late_detection", "map_dropout"};

// A map of `segments` road segments around 24 agents (8 of them targets) near the centre.
Scene grid_scene(int segments, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> noise(0.f, 0.03f);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  Scene s;
  s.scenario_id = "grid" + std::to_string(segments);
  for (int t = 0; t < kSteps; ++t) s.timestamps[t] = 0.1 * t;
  for (int a = 0; a < 24; ++a) {
    AgentTrack tr;
    tr.id = a;
    tr.type = a % 5 == 4 ? AgentType::kPedestrian : AgentType::kVehicle;
    tr.width = tr.type == AgentType::kPedestrian ? 0.6f : 2.f;
    tr.length = tr.type == AgentType::kPedestrian ? 0.6f : 4.6f;
    tr.height = 1.6f;
    tr.predict = a < kTargets;
    const float x0 = 30.f * u(rng), y0 = 30.f * u(rng), h = 3.14159f * u(rng), v = 8.f + 4.f * u(rng);
    for (int t = 0; t < kSteps; ++t) {
      tr.valid[t] = 1;
      tr.x[t] = x0 + std::cos(h) * v * 0.1f * static_cast<float>(t - kCurrentStep);
      tr.y[t] = y0 + std::sin(h) * v * 0.1f * static_cast<float>(t - kCurrentStep);
      tr.heading[t] = h;
      tr.vx[t] = std::cos(h) * v;
      tr.vy[t] = std::sin(h) * v;
    }
    s.agents.push_back(tr);
  }
  s.sdc_index = 0;
  // Polylines of 40 m (80 segments at 0.5 m, gently curved, 3 cm survey
  // noise: as WOMD's, no two consecutive segments collinear) at random places
  // and headings within 150 m of the centre, until `segments` point pairs.
  std::uniform_real_distribution<float> where(-150.f, 150.f);
  for (int left = segments, id = 0; left > 0; ++id) {
    MapFeature f;
    f.id = id;
    const int k = id % 7;
    f.kind = k < 3 ? MapKind::kLane : (k < 5 ? MapKind::kRoadLine : (k < 6 ? MapKind::kRoadEdge : MapKind::kCrosswalk));
    f.subtype = f.kind == MapKind::kLane ? 2 : (f.kind == MapKind::kCrosswalk ? 0 : 1);
    const int n = std::min(left, 80) + 1;
    float x = where(rng), y = where(rng), h = 3.14159f * u(rng);
    const float bend = 0.01f * u(rng);
    for (int i = 0; i < n; ++i) {
      f.points.push_back({x + noise(rng), y + noise(rng), 0.f});
      x += 0.5f * std::cos(h);
      y += 0.5f * std::sin(h);
      h += bend;
    }
    left -= n - 1;
    s.map.push_back(std::move(f));
  }
  return s;
}

struct Fixture {
  AgentBatch batch{kTargets};
  std::vector<ModelInput> inputs;  // one per variant
};

const Fixture& fixture(int segments) {
  static std::map<int, Fixture> all;
  auto it = all.find(segments);
  if (it != all.end()) return it->second;
  const auto dir = (std::filesystem::temp_directory_path() / ("trajrobust-bench-raster-" + std::to_string(segments))).string();
  write_dataset(dir, 1, [&](uint64_t) { return grid_scene(segments, 5); }, DatasetWriteOptions{});
  Fixture& f = all[segments];
  BatchReader reader(list_shards({dir}), kTargets);
  reader.next(f.batch);
  for (const char* v : kVariants) {
    f.inputs.emplace_back(kTargets);
    build_model_input(f.batch, parse_perturbation(v), 0, f.inputs.back());
  }
  return f;
}

void set_counters(benchmark::State& state, uint64_t rasters) {
  state.counters["rasters/s"] = benchmark::Counter(static_cast<double>(rasters), benchmark::Counter::kIsRate);
}

// One raster of one target, Embree index already built.
void BM_RasterEmbree(benchmark::State& state, bool rays) {
  const Fixture& f = fixture(static_cast<int>(state.range(0)));
  const RoadScene road(*f.batch.shards[0], 0);
  state.counters["segments"] = road.num_segments();
  std::vector<float> out(raster::kFloats);
  SceneContext ctx;
  uint64_t n = 0;
  for (auto _ : state) {
    rasterize_embree(f.inputs[0], static_cast<int>(n % kTargets), road, ctx, out.data(), rays);
    benchmark::DoNotOptimize(out.data());
    ++n;
  }
  set_counters(state, n);
}

void BM_RasterOpenCv(benchmark::State& state, RasterBackend backend) {
  const Fixture& f = fixture(static_cast<int>(state.range(0)));
  std::vector<float> out(raster::kFloats);
  SceneContext ctx;
  uint64_t n = 0;
  for (auto _ : state) {
    rasterize(f.inputs[0], static_cast<int>(n % kTargets), backend, ctx, out.data());
    benchmark::DoNotOptimize(out.data());
    ++n;
  }
  set_counters(state, n);
}

// Building one scene's road index (chords, quads, BVH).
void BM_RoadSceneBuild(benchmark::State& state) {
  const Fixture& f = fixture(static_cast<int>(state.range(0)));
  for (auto _ : state) {
    const RoadScene road(*f.batch.shards[0], 0);
    benchmark::DoNotOptimize(road.num_segments());
  }
}

// A whole scene: 8 targets x 4 variants. Embree builds the scene's index once
// (inside the timing); OpenCV redraws everything per raster. range(1) threads
// each do whole scenes (the sweep's unit of reuse).
void BM_Scene(benchmark::State& state, RasterBackend backend) {
  const Fixture& f = fixture(static_cast<int>(state.range(0)));
  const int threads = static_cast<int>(state.range(1));
  tbb::global_control limit(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
  uint64_t n = 0;
  for (auto _ : state) {
    tbb::parallel_for(0, threads, [&](int) {
      std::unique_ptr<RoadScene> road;
      if (backend == RasterBackend::kEmbree) road = std::make_unique<RoadScene>(*f.batch.shards[0], 0);
      std::vector<float> out(raster::kFloats);
      SceneContext ctx;
      for (const ModelInput& in : f.inputs)
        for (int s = 0; s < kTargets; ++s) {
          if (road)
            rasterize_embree(in, s, *road, ctx, out.data());
          else
            rasterize(in, s, backend, ctx, out.data());
          benchmark::DoNotOptimize(out.data());
        }
    });
    n += static_cast<uint64_t>(threads);
  }
  state.counters["scenes/s"] = benchmark::Counter(static_cast<double>(n), benchmark::Counter::kIsRate);
}

// Every observed target of the model benchmark's scenes (BM_Model), on 2
// threads as there: the raster's share of MotionCNN's time per agent. `canvas`:
// into a per-thread RasterCanvas, as MotionCNN draws (only what the last
// raster drew is cleared); else the whole 5 MB float raster each time.
void BM_RasterModelScenes(benchmark::State& state, bool canvas) {
  tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 2);
  const auto& bs = bench::generated_batches();
  const auto original = parse_perturbation("original");
  uint64_t n = 0;
  for (auto _ : state) {
    tbb::parallel_for(std::size_t{0}, bs.size(), [&](std::size_t i) {
      ModelInput in(bench::kGeneratedBatch);
      build_model_input(bs[i], original, 0, in);
      thread_local RasterCanvas kept;
      std::vector<float> out(canvas ? 0 : raster::kFloats);
      SceneContext ctx;
      for (int s = 0; s < bs[i].size(); ++s) {
        if (!in.observed(s)) continue;
        if (canvas) {
          rasterize(in, s, RasterBackend::kEmbree, ctx, kept);
          benchmark::DoNotOptimize(kept.data.data());
        } else {
          rasterize(in, s, RasterBackend::kEmbree, ctx, out.data());
          benchmark::DoNotOptimize(out.data());
        }
      }
    });
    for (const auto& b : bs) n += static_cast<uint64_t>(b.size());
  }
  state.counters["agents/s"] = benchmark::Counter(static_cast<double>(n), benchmark::Counter::kIsRate);
}

// The same batches as the sweep runs them under the study's four inputs
// (original, missing road, late detection, noisy heading; perturbation seed 0):
// each batch's four inputs are built and handed over together on one thread,
// so its scenes' road indices are built once for all four and each target's
// rasters share their unchanged layers. `model`: MotionCNN's int8 engine,
// raster included (predict_each); otherwise the rasters alone
// (rasterize_each). Their ratio
// is the raster's share of MotionCNN on the sweep's path, where
// BM_RasterModelScenes (the original input only) builds an index for every
// 8 or so rasters and never skips the road.
void BM_StudyMix(benchmark::State& state, bool model) {
  tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 2);
  std::unique_ptr<Predictor> p;
  if (model) {
    const ModelOptions options{default_weights_dir(), Backend::kEngine, Precision::kInt8, {}};
    if (!std::filesystem::exists(weights_path("motioncnn", options))) {
      state.SkipWithError(("no weights at " + weights_path("motioncnn", options) + " (make -f Makefile.ci train)").c_str());
      return;
    }
    p = make_predictor("motioncnn", options);
  }
  const std::vector<Perturbation> inputs = parse_perturbation_list(study_perturbation_list());
  const auto& bs = bench::generated_batches();
  uint64_t n = 0;
  for (auto _ : state) {
    tbb::parallel_for(std::size_t{0}, bs.size(), [&](std::size_t i) {
      std::vector<ModelInput> in(inputs.size(), ModelInput(bench::kGeneratedBatch));
      std::vector<const ModelInput*> ins;
      for (std::size_t k = 0; k < inputs.size(); ++k) {
        build_model_input(bs[i], inputs[k], 0, in[k]);
        ins.push_back(&in[k]);
      }
      if (p) {
        std::vector<Prediction> preds(inputs.size(), Prediction(bench::kGeneratedBatch, p->modes()));
        std::vector<Prediction*> outs;
        for (Prediction& pred : preds) outs.push_back(&pred);
        p->predict_each(ins, outs);
        benchmark::DoNotOptimize(preds.front().x.data());
        return;
      }
      thread_local RasterCanvas kept;
      SceneContext ctx;
      for (int s = 0; s < bs[i].size(); ++s)
        rasterize_each(ins, s, RasterBackend::kEmbree, ctx, kept, [&](std::size_t) { benchmark::DoNotOptimize(kept.data.data()); });
    });
    for (const auto& b : bs) n += static_cast<uint64_t>(b.size()) * inputs.size();
  }
  state.counters["agents/s"] = benchmark::Counter(static_cast<double>(n), benchmark::Counter::kIsRate);
}

// Both cores' int8 peak (the probe `trajrobust info --compute` measures:
// vpdpbusd, or AVX2's vpmaddubsw + vpmaddwd) doing the multiply-accumulates
// MotionCNN's network does for BM_StudyMix's agents and inputs, half on each
// of two threads. Its time over BM_StudyMix/motioncnn's is MotionCNN's
// fraction of the 2-core peak end to end, raster included (issue 18, goal 2).
void BM_StudyMixPeak(benchmark::State& state) {
  const auto probe = kernels::best_int8_probe().run;
  if (!probe) {
    state.SkipWithError("no int8 probe for this CPU");
    return;
  }
  const ModelOptions options{default_weights_dir(), Backend::kEngine, Precision::kInt8, {}};
  if (!std::filesystem::exists(weights_path("motioncnn", options))) {
    state.SkipWithError(("no weights at " + weights_path("motioncnn", options) + " (make -f Makefile.ci train)").c_str());
    return;
  }
  uint64_t agents = 0;
  for (const auto& b : bench::generated_batches()) agents += static_cast<uint64_t>(b.size());
  agents *= parse_perturbation_list(study_perturbation_list()).size();
  const double macs = static_cast<double>(agents) * static_cast<double>(make_predictor("motioncnn", options)->macs_per_target());
  int32_t sink[2] = {0, 0};
  const double per_round = static_cast<double>(probe(1, &sink[0]));  // the MACs of one round
  const uint64_t rounds = std::max<uint64_t>(1, static_cast<uint64_t>(macs / (2 * per_round)));  // each thread half
  uint64_t done = 0;
  for (auto _ : state) {
    uint64_t other = 0;
    std::thread second([&] { other = probe(rounds, &sink[1]); });
    done += probe(rounds, &sink[0]);
    second.join();
    done += other;
  }
  benchmark::DoNotOptimize(sink);
  state.counters["GMAC/s"] = benchmark::Counter(static_cast<double>(done) / 1e9, benchmark::Counter::kIsRate);
}

const bool kRegistered = [] {
  benchmark::RegisterBenchmark("BM_StudyMix/motioncnn", BM_StudyMix, true)->Unit(benchmark::kMillisecond)->UseRealTime();
  benchmark::RegisterBenchmark("BM_StudyMix/raster", BM_StudyMix, false)->Unit(benchmark::kMillisecond)->UseRealTime();
  benchmark::RegisterBenchmark("BM_StudyMix/peak", BM_StudyMixPeak)->Unit(benchmark::kMillisecond)->UseRealTime();
  // ratio = raster time / MotionCNN time, both under the study's four inputs in turn (2 threads).
  bench::add_ratio("share of MotionCNN's time spent rasterising, the study's four inputs (2 threads)",
                   "BM_StudyMix/motioncnn/real_time", "BM_StudyMix/raster/real_time");
  // ratio = peak time / MotionCNN time for the same multiply-accumulates (goal 2: at least 0.35).
  bench::add_ratio("MotionCNN end to end on the study's four inputs: fraction of the 2-core int8 peak",
                   "BM_StudyMix/motioncnn/real_time", "BM_StudyMix/peak/real_time");
  benchmark::RegisterBenchmark("BM_RasterModelScenes/canvas", BM_RasterModelScenes, true)->Unit(benchmark::kMillisecond)->UseRealTime();
  benchmark::RegisterBenchmark("BM_RasterModelScenes/whole", BM_RasterModelScenes, false)->Unit(benchmark::kMillisecond)->UseRealTime();
  // ratio = raster time / MotionCNN engine time on the same targets (both ms, 2 threads).
  bench::add_ratio("share of MotionCNN's engine time spent rasterising (embree, 2 threads)", "BM_Model/engine_int8/motioncnn/2/real_time",
                   "BM_RasterModelScenes/canvas/real_time");
  bench::add_ratio("speed-up of the canvas over the whole raster (MotionCNN's scenes, 2 threads)", "BM_RasterModelScenes/canvas/real_time",
                   "BM_RasterModelScenes/whole/real_time");
  for (int segs : {1000, 5000, 20000}) {
    const std::string s = std::to_string(segs);
    benchmark::RegisterBenchmark("BM_RoadSceneBuild", BM_RoadSceneBuild)->Arg(segs)->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark("BM_Raster/embree", BM_RasterEmbree, false)->Arg(segs)->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark("BM_Raster/embree_rays", BM_RasterEmbree, true)->Arg(segs)->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark("BM_Raster/opencv_aa", BM_RasterOpenCv, RasterBackend::kOpenCvAA)->Arg(segs)->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark("BM_Raster/opencv_1px", BM_RasterOpenCv, RasterBackend::kOpenCv)->Arg(segs)->Unit(benchmark::kMicrosecond);
    bench::add_ratio("raster, " + s + " segments: embree vs opencv LINE_AA", "BM_Raster/embree/" + s, "BM_Raster/opencv_aa/" + s);
    bench::add_ratio("raster, " + s + " segments: embree vs opencv 1-px", "BM_Raster/embree/" + s, "BM_Raster/opencv_1px/" + s);
    bench::add_ratio("raster, " + s + " segments: embree tiles vs embree rays", "BM_Raster/embree/" + s, "BM_Raster/embree_rays/" + s);
    for (int t : {1, 2}) {
      const std::string a = s + "/" + std::to_string(t);
      for (auto [name, backend] : {std::pair{"embree", RasterBackend::kEmbree}, std::pair{"opencv_aa", RasterBackend::kOpenCvAA},
                                   std::pair{"opencv_1px", RasterBackend::kOpenCv}})
        benchmark::RegisterBenchmark((std::string("BM_Scene/") + name).c_str(), BM_Scene, backend)
            ->Args({segs, t})
            ->Unit(benchmark::kMillisecond)
            ->UseRealTime();
      bench::add_ratio("scene (8 targets x 4 variants), " + s + " segments, " + std::to_string(t) + " thread(s): embree vs opencv LINE_AA",
                       "BM_Scene/embree/" + a + "/real_time", "BM_Scene/opencv_aa/" + a + "/real_time");
      bench::add_ratio("scene (8 targets x 4 variants), " + s + " segments, " + std::to_string(t) + " thread(s): embree vs opencv 1-px",
                       "BM_Scene/embree/" + a + "/real_time", "BM_Scene/opencv_1px/" + a + "/real_time");
    }
  }
  return true;
}();

}  // namespace
}  // namespace trajrobust
