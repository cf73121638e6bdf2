// shards -> batches -> perturbations -> model inputs -> inference -> metrics -> reducer
#include "trajrobust/sweep.h"

#include <tbb/parallel_for.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>

#include <memory>

#include "trajrobust/batch.h"
#include "trajrobust/error.h"
#include "trajrobust/model_input.h"
#include "trajrobust/predictor.h"

namespace trajrobust {

namespace {

// What one batch carries through the pipeline.
struct Work {
  explicit Work(int batch_size) : batch(batch_size), input(batch_size) {}
  AgentBatch batch;
  ModelInput input;
  std::vector<TrajectoryKey> keys;
  std::vector<TrajectoryMetrics> metrics;  // [slot][model][perturbation]
};

}  // namespace

uint64_t verify_and_count_targets(const std::vector<std::string>& shards) {
  // Every shard fully verified up front, in parallel across shards, so the
  // streaming stage (which is serial) only maps and checks structure.
  std::vector<uint64_t> counts(shards.size(), 0);
  std::vector<std::string> errors(shards.size());
  tbb::parallel_for(std::size_t{0}, shards.size(), [&](std::size_t i) {
    try {
      counts[i] = Shard::open(shards[i], Verify::kFull)->target_agents().size();
    } catch (const Error& e) {
      errors[i] = e.what();
    }
  });
  for (const auto& e : errors)
    if (!e.empty()) throw Error(e);  // the first bad shard in list order, whatever finished first
  uint64_t n = 0;
  for (uint64_t c : counts) n += c;
  return n;
}

Reducer run_sweep(const SweepConfig& cfg) {
  std::vector<Perturbation> perts = cfg.perturbations;
  if (perts.empty() || perts.front().kind != PerturbationKind::kOriginal) {
    std::erase_if(perts, [](const Perturbation& p) { return p.kind == PerturbationKind::kOriginal; });
    perts.insert(perts.begin(), parse_perturbation("original"));
  }
  std::vector<std::unique_ptr<Predictor>> models;
  std::vector<ReducerColumn> model_cols, pert_cols;
  for (const auto& name : cfg.models) {
    models.push_back(make_predictor(name, cfg.model_options));
    model_cols.push_back({std::string(models.back()->name()), models.back()->uses()});
  }
  if (models.empty()) throw Error("--models: no models given");
  for (const auto& p : perts) pert_cols.push_back({p.label, p.touches()});
  Reducer reducer(model_cols, pert_cols, cfg.reducer);

  const uint64_t total = verify_and_count_targets(cfg.shards);
  if (total == 0) throw Error(cfg.shards.front() + ": the data has no tracks to predict");
  BatchReader reader(cfg.shards, cfg.batch_size, Verify::kStructure);
  const std::size_t n_models = models.size(), n_perts = perts.size();
  uint64_t done = 0;
  // Batches are read in order, processed in parallel and reduced in order, so
  // the reducer sees the same sequence with any number of threads.
  const std::size_t tokens = 2 * static_cast<std::size_t>(tbb::this_task_arena::max_concurrency());
  tbb::parallel_pipeline(
      tokens,
      tbb::make_filter<void, std::shared_ptr<Work>>(tbb::filter_mode::serial_in_order,
                                                    [&](tbb::flow_control& fc) -> std::shared_ptr<Work> {
                                                      auto w = std::make_shared<Work>(cfg.batch_size);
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
                for (std::size_t pi = 0; pi < n_perts; ++pi) {
                  build_model_input(w->batch, perts[pi], cfg.seed, w->input);
                  for (std::size_t mi = 0; mi < n_models; ++mi) {
                    Prediction pred(w->batch.capacity(), models[mi]->modes());
                    models[mi]->predict(w->input, pred);
                    pred.to_world(w->input);
                    compute_metrics(w->batch, w->input, pred, cfg.compat, tmp.data());
                    for (int s = 0; s < n; ++s) w->metrics[(static_cast<std::size_t>(s) * n_models + mi) * n_perts + pi] = tmp[s];
                  }
                }
                w->keys.resize(static_cast<std::size_t>(n));
                for (int s = 0; s < n; ++s)
                  w->keys[s] = {std::string(w->batch.scenario_id(s)), w->batch.agent_id(s), w->batch.type[s]};
                return w;
              }) &
          tbb::make_filter<std::shared_ptr<Work>, void>(tbb::filter_mode::serial_in_order, [&](std::shared_ptr<Work> w) {
            const std::size_t per = n_models * n_perts;
            for (std::size_t s = 0; s < w->keys.size(); ++s)
              reducer.add(std::move(w->keys[s]), std::span(w->metrics).subspan(s * per, per));
            done += w->keys.size();
            if (cfg.progress) cfg.progress(done, total);
          }));
  return reducer;
}

}  // namespace trajrobust
