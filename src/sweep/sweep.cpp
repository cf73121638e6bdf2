// shards -> batches -> perturbations -> model inputs -> inference -> metrics -> reducer
#include "trajrobust/sweep.h"

#include <tbb/global_control.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>

#include <filesystem>
#include <algorithm>
#include <memory>
#include <span>
#include <nlohmann/json.hpp>

#include "trajrobust/batch.h"
#include "kernels/isa.h"
#include "trajrobust/error.h"
#include "trajrobust/io.h"
#include "trajrobust/model_input.h"
#include "trajrobust/predictor.h"
#include "trajrobust/torch_hooks.h"

namespace trajrobust {

namespace {

// What one batch carries through the pipeline.
struct Work {
  Work(int batch_size, std::size_t perturbations) : batch(batch_size), inputs(perturbations, ModelInput(batch_size)) {}
  AgentBatch batch;
  std::vector<ModelInput> inputs;  // [perturbation], those some model reads built
  std::vector<TrajectoryKey> keys;
  std::vector<TrajectoryMetrics> metrics;  // [slot][model][perturbation]
};

}  // namespace

void check_each_shard(std::size_t n, const char* thrown_note, const char* note,
                      const std::function<std::string(std::size_t)>& check) {
  std::vector<std::string> errors(n);
  tbb::parallel_for(std::size_t{0}, n, [&](std::size_t i) {
    try {
      errors[i] = check(i);
    } catch (const Error& e) {
      errors[i] = e.what() + std::string(thrown_note);
    }
  });
  for (const auto& e : errors)
    if (!e.empty()) throw Error(e + note);
}

uint64_t verify_and_count_targets(const std::vector<std::string>& shards, std::vector<uint32_t>* fingerprints) {
  // Every shard fully verified up front, in parallel across shards, so the
  // streaming stage (which is serial) only maps and checks structure.
  std::vector<uint64_t> counts(shards.size(), 0);
  std::vector<uint32_t> prints(shards.size(), 0);
  check_each_shard(shards.size(), "", "", [&](std::size_t i) {
    const auto shard = Shard::open(shards[i], Verify::kFull);
    counts[i] = shard->target_agents().size();
    prints[i] = shard_fingerprint(*shard);
    return std::string();
  });
  if (fingerprints) *fingerprints = std::move(prints);
  uint64_t n = 0;
  for (uint64_t c : counts) n += c;
  return n;
}

void check_unchanged(const std::vector<std::string>& shards, const std::vector<uint32_t>& fingerprints) {
  check_each_shard(shards.size(), " (changed while the run read the data)", "; no outputs were written", [&](std::size_t i) {
    if (shard_fingerprint(*Shard::open(shards[i], Verify::kFull)) == fingerprints[i]) return std::string();
    return shards[i] + ": replaced while the run read the data: its checksums differ from the ones verified at the start";
  });
}

Reducer run_sweep(const SweepConfig& cfg) {
  std::vector<Perturbation> perts = cfg.perturbations;
  if (perts.empty() || perts.front().kind != PerturbationKind::kOriginal) {
    std::erase_if(perts, [](const Perturbation& p) { return p.kind == PerturbationKind::kOriginal; });
    perts.insert(perts.begin(), parse_perturbation("original"));
  }
  // Batches run on the sweep's TBB threads; libtorch's intra-op threads on top
  // would oversubscribe the cores.
  if (cfg.model_options.backend == Backend::kTorch) torch_hooks("--backend torch").set_threads(1);
  std::vector<std::unique_ptr<Predictor>> models;
  std::vector<ReducerColumn> model_cols, pert_cols;
  for (const auto& name : cfg.models) {
    models.push_back(make_predictor(name, cfg.model_options));
    model_cols.push_back({std::string(models.back()->name()), models.back()->uses()});
  }
  if (models.empty()) throw Error("--models: no models given");
  for (const auto& p : perts) pert_cols.push_back({p.label, p.touches()});
  Reducer reducer(model_cols, pert_cols, cfg.reducer);

  std::vector<uint32_t> fingerprints;
  const uint64_t total = verify_and_count_targets(cfg.shards, &fingerprints);
  if (total == 0 && cfg.share_of_job) return reducer;
  if (total == 0) throw Error(cfg.shards.front() + ": the data has no tracks to predict");
  BatchReader reader(cfg.shards, cfg.batch_size, Verify::kStructure);
  reader.expect_fingerprints(fingerprints);
  const std::size_t n_models = models.size(), n_perts = perts.size();
  // reads[m * n_perts + p]: model m reads something perturbation p changes.
  std::vector<char> reads(n_models * n_perts, 1);
  for (std::size_t mi = 0; mi < n_models; ++mi)
    for (std::size_t pi = 0; pi < n_perts; ++pi)
      reads[mi * n_perts + pi] = !cfg.reuse_unaffected || (models[mi]->uses() & perts[pi].touches()) != 0;
  // build[p]: perturbation p's input is built, because some model reads what
  // it changes (the original always) or it may change a target's last observation.
  std::vector<char> build(n_perts, 0);
  for (std::size_t pi = 0; pi < n_perts; ++pi) {
    build[pi] = pi == 0 || (perts[pi].touches() & kInputTargetPast) != 0;
    for (std::size_t mi = 0; mi < n_models; ++mi) build[pi] |= reads[mi * n_perts + pi];
  }
  uint64_t done = 0;
  // Batches are read in order, processed in parallel and reduced in order, so
  // the reducer sees the same sequence with any number of threads.
  const std::size_t tokens = 2 * static_cast<std::size_t>(tbb::this_task_arena::max_concurrency());
  tbb::parallel_pipeline(
      tokens,
      tbb::make_filter<void, std::shared_ptr<Work>>(tbb::filter_mode::serial_in_order,
                                                    [&](tbb::flow_control& fc) -> std::shared_ptr<Work> {
                                                      auto w = std::make_shared<Work>(cfg.batch_size, n_perts);
                                                      if (!reader.next(w->batch)) {
                                                        fc.stop();
                                                        return nullptr;
                                                      }
                                                      for (int s = 0; s < w->batch.size(); ++s)
                                                        if (w->batch.scene(s).current_step() != kCurrentStep)
                                                          throw Error(w->batch.shards[w->batch.refs[s].shard]->path() +
                                                                      ": scene '" + std::string(w->batch.scenario_id(s)) +
                                                                      "' has current_step " +
                                                                      std::to_string(w->batch.scene(s).current_step()) +
                                                                      "; the sweep needs 10 (10 history steps, 80 future)");
                                                      return w;
                                                    }) &
          tbb::make_filter<std::shared_ptr<Work>, std::shared_ptr<Work>>(
              tbb::filter_mode::parallel,
              [&](std::shared_ptr<Work> w) {
                const int n = w->batch.size();
                w->metrics.assign(static_cast<std::size_t>(n) * n_models * n_perts, TrajectoryMetrics{});
                std::vector<TrajectoryMetrics> tmp(static_cast<std::size_t>(n));
                std::vector<int8_t> original_last;
                // same_targets[p]: every target keeps the original's last
                // observation. A target whose current step is missing may lose
                // it to a perturbation of the past: then even a model of the
                // current state sees another input.
                std::vector<char> same_targets(n_perts, 1);
                for (std::size_t pi = 0; pi < n_perts; ++pi) {
                  if (!build[pi]) continue;
                  build_model_input(w->batch, perts[pi], cfg.seed, w->inputs[pi]);
                  const auto last = std::span(w->inputs[pi].last_observed).first(static_cast<std::size_t>(n));
                  if (pi == 0) original_last.assign(last.begin(), last.end());
                  same_targets[pi] = std::ranges::equal(last, original_last);
                }
                std::vector<const ModelInput*> ins;
                std::vector<std::size_t> which;
                std::vector<Prediction> preds;
                std::vector<Prediction*> outs;
                for (std::size_t mi = 0; mi < n_models; ++mi) {
                  // Every input the model reads something of, in one call (a
                  // model may share work between them); the rest are copies.
                  ins.clear();
                  which.clear();
                  for (std::size_t pi = 0; pi < n_perts; ++pi)
                    if (pi == 0 || !same_targets[pi] || reads[mi * n_perts + pi]) {
                      ins.push_back(&w->inputs[pi]);
                      which.push_back(pi);
                    }
                  preds.assign(which.size(), Prediction(w->batch.capacity(), models[mi]->modes()));
                  outs.clear();
                  for (Prediction& p : preds) outs.push_back(&p);
                  models[mi]->predict_each(ins, outs);
                  for (std::size_t j = 0; j < which.size(); ++j) {
                    const ModelInput& in = *ins[j];
                    preds[j].to_world(in);
                    compute_metrics(w->batch, in, preds[j], cfg.compat, tmp.data());
                    compute_waymo_metrics(w->batch, preds[j], nullptr, tmp.data());
                    for (int s = 0; s < n; ++s)
                      w->metrics[(static_cast<std::size_t>(s) * n_models + mi) * n_perts + which[j]] = tmp[static_cast<std::size_t>(s)];
                  }
                  for (std::size_t pi = 1; pi < n_perts; ++pi) {
                    if (!same_targets[pi] || reads[mi * n_perts + pi]) continue;
                    for (int s = 0; s < n; ++s) {
                      const std::size_t at = (static_cast<std::size_t>(s) * n_models + mi) * n_perts;
                      w->metrics[at + pi] = w->metrics[at];
                    }
                  }
                }
                w->keys.resize(static_cast<std::size_t>(n));
                for (int s = 0; s < n; ++s)
                  w->keys[s] = {std::string(w->batch.scenario_id(s)), w->batch.agent_id(s), w->batch.type[s],
                                classify_track(w->batch, s)};
                return w;
              }) &
          tbb::make_filter<std::shared_ptr<Work>, void>(tbb::filter_mode::serial_in_order, [&](std::shared_ptr<Work> w) {
            const std::size_t per = n_models * n_perts;
            for (std::size_t s = 0; s < w->keys.size(); ++s)
              reducer.add(std::move(w->keys[s]), std::span(w->metrics).subspan(s * per, per));
            done += w->keys.size();
            if (cfg.progress) cfg.progress(done, total);
          }));
  check_unchanged(cfg.shards, fingerprints);  // a shard rewritten in place while mapped
  return reducer;
}

std::string describe_sweep(const SweepConfig& cfg, const Reducer& reducer) {
  // summary.json must be the same bytes with any thread count, so threads and timings go to run.json.
  nlohmann::ordered_json config;
  config["data"] = cfg.data_labels.empty() ? cfg.shards : cfg.data_labels;
  config["shards"] = cfg.shards.size();
  config["models"] = cfg.models;
  std::vector<std::string> labels;
  for (const auto& p : reducer.perturbations()) labels.push_back(p.name);
  config["perturbations"] = labels;
  const bool torch = cfg.model_options.backend == Backend::kTorch;
  config["backend"] = torch ? "torch" : "engine";
  config["precision"] = std::string(precision_name(cfg.model_options.precision));
  if (cfg.model_options.raster) config["raster"] = std::string(raster_backend_name(*cfg.model_options.raster));
  config["weights"] = cfg.model_options.weights_dir.empty() ? default_weights_dir() : cfg.model_options.weights_dir;
  config["seed"] = cfg.seed;
  config["batch"] = cfg.batch_size;
  config["metric_compat"] = cfg.compat == MetricCompat::kIfac23 ? "ifac23" : "standard";
  config["bin_width"] = cfg.reducer.bin_width;
  if (!cfg.external.empty()) {  // their rows follow the built-in models'
    nlohmann::ordered_json ext;
    for (const auto& e : cfg.external) ext[e.name] = e.command;
    config["external"] = ext;
    config["external_format"] = cfg.external_format;
  }
  config["trajrobust_version"] = TRAJROBUST_VERSION;
  return config.dump();
}

RunOutputs write_sweep_outputs(const SweepConfig& cfg, const Reducer& reducer, const OutputDir& out) {
  return write_run_outputs(reducer, describe_sweep(cfg, reducer), out);
}

RunOutputs write_run_outputs(const Reducer& reducer, const std::string& config_json, const OutputDir& out) {
  RunOutputs outputs = reducer.render(config_json, /*with_per_trajectory=*/false);
  write_file_atomic(out.file("summary.json"), outputs.summary_json);
  {  // streamed: a run's rows are most of its outputs' bytes, and need not be held
    AtomicFile csv(out.file("per_trajectory.csv"));
    reducer.write_per_trajectory_csv([&](const std::string& rows) { csv.write(rows.data(), rows.size()); });
    csv.commit();
  }
  write_file_atomic(out.file("histograms.csv"), outputs.histograms_csv);
  write_file_atomic(out.file("table.md"), outputs.table_md);
  return outputs;
}

nlohmann::ordered_json run_record(const Reducer& reducer, double seconds) {
  nlohmann::ordered_json run;
  run["threads"] = tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism);
  run["isa"] = std::string(kernels::isa_name(kernels::active_isa()));
  run["seconds"] = seconds;
  run["trajectories"] = reducer.size();
  run["trajectories_per_second"] = seconds > 0 ? static_cast<double>(reducer.size()) / seconds : 0.0;
  return run;
}

RunOutputs write_sweep_folder(const SweepConfig& cfg, const Reducer& reducer, double seconds, OutputDir& out,
                              nlohmann::ordered_json mpi) {
  RunOutputs outputs = write_sweep_outputs(cfg, reducer, out);
  auto run = run_record(reducer, seconds);
  if (!mpi.is_null()) run["mpi"] = std::move(mpi);
  out.commit(std::move(run));
  return outputs;
}

}  // namespace trajrobust
