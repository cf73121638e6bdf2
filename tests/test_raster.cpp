// The rasterisers: Embree against the OpenCV reference, exact widths and
// rotation invariance, reuse of a scene's road index, perturbations, bad
// geometry, and the Embree segment query against the scan.
#include <gtest/gtest.h>

#include <tbb/parallel_for.h>

#include <array>
#include <cmath>
#include <cstring>
#include <random>

#include "datasets/synthetic/generator.h"
#include "src/inputs/road_index_internal.h"
#include "tests/raster_agreement.h"
#include "tests/test_util.h"
#include "trajrobust/batch.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/features.h"
#include "trajrobust/rasterizer.h"

namespace trajrobust {
namespace {

using testing::Iou;
using testing::rotated;

constexpr double kMinIou = 0.9;
// Channels with fewer on pixels than this over the whole test are not judged.
constexpr double kMinPixels = 200;
// The headings (radians added to each target's frame) the agreement covers.
const float kRotations[] = {0.f, 0.3f, 0.785398f, 1.5708f, 2.4f, 3.14159f};

class Raster : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    DatasetWriteOptions opt;
    opt.scenes_per_shard = 8;
    write_dataset(dir_->file("d"), 8, [](uint64_t i) { return synth::generate_scene(11, i); }, opt);
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  static std::vector<AgentBatch> batches(int size = 32) {
    std::vector<AgentBatch> out;
    BatchReader reader(list_shards({dir_->file("d")}), size);
    AgentBatch b(size);
    while (reader.next(b)) out.push_back(b);
    return out;
  }
  static testing::TempDir* dir_;
};
testing::TempDir* Raster::dir_ = nullptr;

TEST_F(Raster, EmbreeAgreesWithOpenCvAtEveryHeading) {
  // Roads against LINE_AA (equal coverage quality); boxes against the
  // reference's aliased fill (both: the pixels whose centres are inside).
  std::vector<float> e(raster::kFloats), aa(raster::kFloats), l8(raster::kFloats);
  SceneContext ctx;
  Iou road[raster::kRoadChannels], boxes[raster::kChannels], road_l8[raster::kRoadChannels];
  for (const AgentBatch& b : batches()) {
    ModelInput in(b.capacity());
    build_model_input(b, parse_perturbation("original"), 0, in);
    for (float angle : kRotations) {
      const ModelInput r = rotated(in, angle);
      for (int s = 0; s < b.size(); s += 2) {
        if (!r.observed(s)) continue;
        rasterize(r, s, RasterBackend::kEmbree, ctx, e.data());
        rasterize(r, s, RasterBackend::kOpenCvAA, ctx, aa.data());
        rasterize(r, s, RasterBackend::kOpenCv, ctx, l8.data());
        for (int c = 0; c < raster::kChannels; ++c) {
          if (c < raster::kRoadChannels) {
            road[c].add_channel(e.data(), aa.data(), c);
            road_l8[c].add_channel(e.data(), l8.data(), c);
          } else {
            boxes[c].add_channel(e.data(), l8.data(), c);
          }
        }
      }
    }
  }
  for (int c = 0; c < raster::kRoadChannels; ++c) {
    EXPECT_GT(road[c].uni, kMinPixels) << "channel " << c;
    EXPECT_GE(road[c].value(), kMinIou) << "road channel " << c << " against LINE_AA";
    // 1-pixel aliased lines: reported, not judged (a line on a pixel border lights either row).
    std::printf("road channel %d IoU: %.3f against LINE_AA, %.3f against 1-pixel lines\n", c, road[c].value(), road_l8[c].value());
  }
  int judged = 0;
  for (int c = raster::kRoadChannels; c < raster::kChannels; ++c) {
    if (boxes[c].uni < kMinPixels) continue;
    ++judged;
    EXPECT_GE(boxes[c].value(), kMinIou) << "box channel " << c;
  }
  EXPECT_GE(judged, 11);  // at least every target channel
}

// One long straight road line through the raster, and a target at the origin.
Scene line_scene(const std::vector<MapPoint>& points, MapKind kind = MapKind::kRoadLine) {
  Scene s;
  s.scenario_id = "line";
  for (int t = 0; t < kSteps; ++t) s.timestamps[t] = 0.1 * t;
  AgentTrack a;
  a.id = 1;
  a.type = AgentType::kVehicle;
  a.width = 2;
  a.length = 4.5;
  a.height = 1.5;
  a.predict = true;
  for (int t = 0; t < kSteps; ++t) {
    a.valid[t] = 1;
    a.x[t] = 0.1f * t - 1.f;
    a.vx[t] = 1.f;
  }
  s.agents.push_back(a);
  s.sdc_index = 0;
  MapFeature f;
  f.id = 7;
  f.kind = kind;
  f.subtype = kind == MapKind::kRoadLine ? 1 : 0;
  f.points = points;
  s.map.push_back(f);
  return s;
}

std::shared_ptr<const Shard> write_one(const testing::TempDir& dir, const Scene& s, const std::string& name) {
  write_dataset(dir.file(name), 1, [&](uint64_t) { return s; }, DatasetWriteOptions{});
  return Shard::open(list_shards({dir.file(name)}).front());
}

TEST_F(Raster, RaysAndTilesDrawTheSameRoad) {
  const auto bs = batches();
  const AgentBatch& b = bs.front();
  ModelInput in(b.capacity());
  build_model_input(b, parse_perturbation("noisy_heading"), 0, in);
  std::vector<float> tiles(raster::kRoadChannels * raster::kPixels), rays(tiles.size());
  for (int s = 0; s < b.size(); s += 3) {
    const auto held = road_scene(b, s);
    const RoadScene& road = *held;
    road.draw(in.frame[static_cast<std::size_t>(s)], nullptr, tiles.data());
    road.draw_rays(in.frame[static_cast<std::size_t>(s)], nullptr, rays.data());
    float worst = 0;
    for (std::size_t i = 0; i < tiles.size(); ++i) worst = std::max(worst, std::abs(tiles[i] - rays[i]));
    // The ray path keeps the 8 highest-ordered features per pixel and works in metres, the tiles in pixels.
    EXPECT_LT(worst, 1e-3f) << "slot " << s;
  }
}

TEST_F(Raster, LinesHaveTheirExactWidthAtEveryRotation) {
  testing::TempDir dir;
  // A 60 m line through the raster, 5.3 m to the left of the target, sampled every 0.5 m.
  std::vector<MapPoint> pts;
  for (int i = 0; i <= 120; ++i) pts.push_back({-20.f + 0.5f * static_cast<float>(i), 5.3f, 0.f});
  const auto sh = write_one(dir, line_scene(pts), "line");
  AgentBatch b(1);
  b.push(sh, 0);
  ModelInput in(1);
  build_model_input(b, parse_perturbation("original"), 0, in);
  const auto held = road_scene(b, 0);
  const RoadScene& road = *held;
  EXPECT_EQ(road.num_segments(), 1) << "a straight polyline is one chord";
  const float colour = raster::road_colour(raster::roadgraph_type(MapKind::kRoadLine, 1))[0];
  std::vector<float> out(raster::kFloats);
  for (float angle : {0.f, 0.2f, 0.5f, 0.785398f, 1.1f}) {
    const ModelInput r = rotated(in, angle);
    road.draw(r.frame[0], nullptr, out.data());
    double ink = 0;
    for (std::size_t p = 0; p < raster::kPixels; ++p) ink += out[p];
    // Ink = (length x width + the two round caps) x colour, in pixels. Point
    // sampling the one-pixel ramp costs a few percent where the pixel grid lines
    // up with the line (45 degrees); 1-pixel aliased lines vary by up to 41%.
    const double w = raster::kRoadLineWidthPixels;
    const double expected = (60.0 / raster::kMetresPerPixel * w + 3.14159265 * w * w / 4) * colour;
    EXPECT_NEAR(ink, expected, 0.05 * expected) << "rotation " << angle;
  }
}

TEST_F(Raster, SameBytesWhateverTheOrderAndThreads) {
  const auto bs = batches();
  const AgentBatch& b = bs.front();
  ModelInput in(b.capacity());
  build_model_input(b, parse_perturbation("noisy_heading"), 0, in);
  std::vector<std::vector<float>> first(static_cast<std::size_t>(b.size())), again(first.size());
  SceneContext ctx;
  for (int s = 0; s < b.size(); ++s) {
    first[static_cast<std::size_t>(s)].resize(raster::kFloats);
    rasterize(in, s, RasterBackend::kEmbree, ctx, first[static_cast<std::size_t>(s)].data());
  }
  // Reverse order, two threads (each with its own road-scene cache, built anew).
  tbb::parallel_for(0, b.size(), [&](int i) {
    const int s = b.size() - 1 - i;
    SceneContext local;
    again[static_cast<std::size_t>(s)].resize(raster::kFloats);
    rasterize(in, s, RasterBackend::kEmbree, local, again[static_cast<std::size_t>(s)].data());
  });
  for (int s = 0; s < b.size(); ++s)
    EXPECT_EQ(0, std::memcmp(first[static_cast<std::size_t>(s)].data(), again[static_cast<std::size_t>(s)].data(),
                             raster::kFloats * sizeof(float)))
        << "slot " << s;
}

// A canvas reused from target to target (as MotionCNN keeps one per thread)
// holds exactly the fresh raster, and nothing non-zero lies outside the
// rectangles its ink reports (nor outside their bounds): the int8 path
// quantises only those rectangles, and its stem skips rows by the bounds. Perturbations
// alternate so a road-less raster follows a full one and back.
TEST_F(Raster, ACanvasReusedAcrossTargetsHoldsTheFreshRasterAndBoundsIt) {
  const auto bs = batches();
  const AgentBatch& b = bs.front();
  std::vector<ModelInput> inputs;
  for (const char* p : {"original", "missing_road", "map_dropout", "late_detection"}) {
    inputs.emplace_back(b.capacity());
    build_model_input(b, parse_perturbation(p), 0, inputs.back());
  }
  std::vector<float> fresh(raster::kFloats);
  SceneContext ctx;
  for (RasterBackend backend : {RasterBackend::kEmbree, RasterBackend::kOpenCv, RasterBackend::kEmbree}) {
    RasterCanvas canvas;
    int checked = 0, tight = 0;
    std::size_t ink_total = 0, bound_total = 0;
    for (int s = 0; s < b.size(); ++s)
      for (std::size_t p = 0; p < inputs.size(); ++p) {
        const ModelInput& in = inputs[(p + static_cast<std::size_t>(s)) % inputs.size()];
        if (!in.observed(s)) continue;
        rasterize(in, s, backend, ctx, fresh.data());
        rasterize(in, s, backend, ctx, canvas);
        ASSERT_EQ(0, std::memcmp(fresh.data(), canvas.data.data(), raster::kFloats * sizeof(float)))
            << raster_backend_name(backend) << " slot " << s;
        // The union of the ink's rectangles, each inside its channel's bounds.
        std::vector<uint8_t> inked(raster::kFloats, 0);
        for (const RasterInk::Rect& k : canvas.ink.rects) {
          const kernels::PixelRect& b = canvas.ink.bounds[static_cast<std::size_t>(k.channel)];
          ASSERT_TRUE(k.r.c0 >= b.c0 && k.r.c1 <= b.c1 && k.r.r0 >= b.r0 && k.r.r1 <= b.r1) << "channel " << k.channel;
          for (int row = 0; row < k.r.height(); ++row)
            std::fill_n(inked.begin() + static_cast<std::ptrdiff_t>(rect_offset(k.r, k.channel) + static_cast<std::size_t>(row) * raster::kSize),
                        k.r.width(), 1);
        }
        std::size_t ink_pixels = 0, bound_pixels = 0;
        for (int ch = 0; ch < raster::kChannels; ++ch) {
          const kernels::PixelRect r = canvas.ink.bounds[static_cast<std::size_t>(ch)];
          tight += r.width() * r.height() < raster::kSize * raster::kSize;
          bound_pixels += static_cast<std::size_t>(std::max(0, r.width()) * std::max(0, r.height()));
          for (int row = 0; row < raster::kSize; ++row)
            for (int col = 0; col < raster::kSize; ++col) {
              const std::size_t at = static_cast<std::size_t>(ch) * raster::kPixels + static_cast<std::size_t>(row) * raster::kSize +
                                     static_cast<std::size_t>(col);
              ink_pixels += inked[at];
              if (!inked[at]) {
                ASSERT_EQ(canvas.data[at], 0.f) << "channel " << ch << " pixel " << row << "," << col << " outside what was reported";
              }
            }
        }
        ASSERT_LE(ink_pixels, bound_pixels);
        ink_total += ink_pixels;
        bound_total += bound_pixels;
        // Its patches (MotionCNN training's stem input) put back in place are the raster.
        for (int k : {4, 7}) {
          std::vector<float> patches(raster::kFloats, NAN), back(raster::kFloats, 0.f);
          std::array<kernels::PatchBlock, raster::kChannels> blocks;
          const std::size_t used = to_patches(canvas, k, patches.data(), blocks.data());
          ASSERT_LE(used, raster::kFloats);
          for (int ch = 0; ch < raster::kChannels; ++ch) {
            const kernels::PatchBlock& pb = blocks[static_cast<std::size_t>(ch)];
            const float* q = patches.data() + pb.offset;
            for (int i = pb.i0; i < pb.i1; ++i)
              for (int j = pb.j0; j < pb.j1; ++j)
                for (int t = 0; t < k * k; ++t, ++q) {
                  ASSERT_LT(static_cast<std::size_t>(q - patches.data()), used);
                  back[static_cast<std::size_t>(ch) * raster::kPixels + static_cast<std::size_t>(i * k + t / k) * raster::kSize +
                       static_cast<std::size_t>(j * k + t % k)] = *q;
                }
          }
          ASSERT_EQ(0, std::memcmp(back.data(), canvas.data.data(), raster::kFloats * sizeof(float)))
              << raster_backend_name(backend) << " slot " << s << ", " << k << " x " << k << " patches";
        }
        ++checked;
      }
    EXPECT_GT(checked, 8);
    // The embree backend reports tight rectangles; OpenCV's are whole channels.
    // and ink a good deal tighter than its bounds, the other agents' boxes being scattered.
    if (backend == RasterBackend::kEmbree) {
      EXPECT_GT(tight, checked * raster::kChannels / 2);
      EXPECT_LT(ink_total * 2, bound_total);
    } else {
      EXPECT_EQ(tight, 0);
      EXPECT_EQ(ink_total, bound_total);
    }
  }
}

// One target's rasters under several inputs, drawn into one canvas layer by
// layer (MotionCNN's predict_each, the sweep's path): at each visit the canvas
// holds exactly the fresh raster of that input and its ink's bounds, every
// observed input is visited once, and the layers the study's perturbations
// share are in fact kept (late detection keeps the original's road and other
// agents; missing road their boxes), so the saving is real. Inputs that change
// the frame (noisy heading, position noise), the map (map dropout) or the
// other agents (agent removal) redraw what they change.
TEST_F(Raster, EachInputsRastersInOneCanvasAreTheFreshOnesAndShareTheirLayers) {
  const auto bs = batches();
  const AgentBatch& b = bs.front();
  std::vector<ModelInput> inputs;
  for (const char* p : {"original", "missing_road", "late_detection", "noisy_heading", "map_dropout", "agent_removal",
                        "position_noise", "history_length"}) {
    inputs.emplace_back(b.capacity());
    build_model_input(b, parse_perturbation(p), 0, inputs.back());
  }
  std::vector<const ModelInput*> ins;
  for (const ModelInput& in : inputs) ins.push_back(&in);
  std::vector<float> fresh(raster::kFloats);
  SceneContext ctx, fresh_ctx;
  // One canvas throughout: each backend starts on what the last one drew
  // (tiles after rays, tiles after OpenCV's whole channels).
  RasterCanvas canvas;
  for (RasterBackend backend : {RasterBackend::kEmbree, RasterBackend::kEmbreeRays, RasterBackend::kEmbree, RasterBackend::kOpenCv,
                                RasterBackend::kEmbree}) {
    RasterCanvas single;
    int visits = 0, road_draws = 0, others_draws = 0, with_road = 0;
    uint64_t road_version = 0, others_version = 0;
    for (int s = 0; s < b.size(); s += backend == RasterBackend::kEmbree ? 1 : 5) {
      std::vector<int> seen(inputs.size(), 0);
      rasterize_each(ins, s, backend, ctx, canvas, [&](std::size_t k) {
        ASSERT_LT(k, inputs.size());
        ++seen[k];
        rasterize(inputs[k], s, backend, fresh_ctx, fresh.data());
        ASSERT_EQ(0, std::memcmp(fresh.data(), canvas.data.data(), raster::kFloats * sizeof(float)))
            << raster_backend_name(backend) << " slot " << s << " input " << inputs[k].perturbation.label;
        single.data.clear();  // a canvas of its own: the fresh ink
        rasterize(inputs[k], s, backend, fresh_ctx, single);
        for (int ch = 0; ch < raster::kChannels; ++ch) {
          const kernels::PixelRect a = canvas.ink.bounds[static_cast<std::size_t>(ch)], f = single.ink.bounds[static_cast<std::size_t>(ch)];
          ASSERT_TRUE(a.c0 == f.c0 && a.c1 == f.c1 && a.r0 == f.r0 && a.r1 == f.r1)
              << raster_backend_name(backend) << " slot " << s << " input " << inputs[k].perturbation.label << " channel " << ch;
        }
        ++visits;
        with_road += !inputs[k].map_removed();
        road_draws += canvas.layers[0].version != road_version;
        others_draws += canvas.layers[2].version != others_version;
        road_version = canvas.layers[0].version;
        others_version = canvas.layers[2].version;
      });
      for (std::size_t k = 0; k < inputs.size(); ++k) ASSERT_EQ(seen[k], inputs[k].observed(s) ? 1 : 0) << "slot " << s << " input " << k;
    }
    EXPECT_GT(visits, 20) << raster_backend_name(backend);
    if (backend == RasterBackend::kOpenCv) continue;
    // Late detection, history length and agent removal keep the original's
    // road; missing road, late detection, history length and map dropout its
    // other agents. A layer's redraws are the visits where its version
    // changed (clearing the road for missing road among them).
    EXPECT_LT(road_draws, with_road) << raster_backend_name(backend);
    EXPECT_LT(others_draws * 4, visits * 3) << raster_backend_name(backend);
  }
}

// The road index merges a polyline's points into one chord by road::within_chord,
// which divides only for points near the tolerance's edge. Its answers must be
// those of dividing for every point (the form it replaced), or the segments,
// and so every raster, would change: polylines with noise at the tolerance's
// scale, points behind the start and past the end, and repeated points.
TEST(RoadIndex, ChordMergingDividesOnlyNearTheEdgeWithTheSameAnswers) {
  const auto dividing = [](const float* gx, const float* gy, uint32_t a, uint32_t b) {
    const double dx = gx[b] - gx[a], dy = gy[b] - gy[a], len = std::sqrt(dx * dx + dy * dy);
    if (len <= 0) return false;
    for (uint32_t p = a + 1; p < b; ++p) {
      const double ex = gx[p] - gx[a], ey = gy[p] - gy[a];
      const double along = (ex * dx + ey * dy) / len, across = std::fabs(ex * dy - ey * dx) / len;
      if (across > road::kMergeToleranceM || along < 0 || along > len) return false;
    }
    return true;
  };
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> unit(-1.f, 1.f);
  constexpr int kPoints = 12;
  int merged = 0, split = 0;
  for (int trial = 0; trial < 200000; ++trial) {
    float gx[kPoints], gy[kPoints];
    const float x0 = 1000.f * unit(rng), y0 = 1000.f * unit(rng), h = 3.2f * unit(rng), step = trial % 17 == 0 ? 0.f : 0.5f;
    // Across-noise around the tolerance; some points slide back or past the end.
    const float noise = road::kMergeToleranceM * (trial % 3 == 0 ? 1.05f : 0.98f);
    for (int p = 0; p < kPoints; ++p) {
      const float along = step * static_cast<float>(p) + (trial % 5 == 0 ? 0.6f * unit(rng) : 0.f), across = noise * unit(rng);
      gx[p] = x0 + along * std::cos(h) - across * std::sin(h);
      gy[p] = y0 + along * std::sin(h) + across * std::cos(h);
    }
    for (uint32_t b = 1; b < kPoints; ++b) {
      const bool expect = dividing(gx, gy, 0, b), got = road::within_chord(gx, gy, 0, b);
      ASSERT_EQ(got, expect) << "trial " << trial << " end " << b;
      (expect ? merged : split) += 1;
    }
  }
  // Both answers were exercised many times over.
  EXPECT_GT(merged, 100000);
  EXPECT_GT(split, 100000);
}

// The road raster's binning (kernels::tile_reach) keeps exactly the tiles
// whose centre is within reach by road::segment_distance2, on every ISA: the
// bins, and so the ink rectangles, do not depend on the machine.
TEST(RoadIndex, TileBinningIsTheSegmentDistanceOnEveryIsa) {
  constexpr int T = kernels::kTile, kTiles = raster::kSize / T;
  std::mt19937 rng(41);
  std::uniform_real_distribution<float> pos(-30.f, raster::kSize + 30.f), len(-40.f, 40.f);
  int kept = 0, dropped = 0;
  for (int i = 0; i < 4000; ++i) {
    const float x0 = pos(rng), y0 = pos(rng);
    const bool dot = i % 23 == 0, axis = i % 7 == 0;  // zero length; horizontal, along a row of tile centres
    const float x1 = dot ? x0 : x0 + len(rng), y1 = dot || axis ? y0 : y0 + len(rng);
    const int tx0 = static_cast<int>(rng() % kTiles), tx1 = tx0 + static_cast<int>(rng() % (kTiles - tx0));
    const int ty0 = static_cast<int>(rng() % kTiles), ty1 = ty0 + static_cast<int>(rng() % (kTiles - ty0));
    const RoadScene::Segment seg{x0, y0, x1, y1, 0, 0, 0, 0, false};
    const auto d2 = [&](int tx, int ty) {
      return road::segment_distance2(static_cast<float>(tx * T) + 0.5f * (T - 1), static_cast<float>(ty * T) + 0.5f * (T - 1), seg);
    };
    // Mostly a reach exactly at one tile's distance, where one rounding
    // differently (a fused multiply-add) flips the answer; else the raster's.
    const float reach2 = i % 4 == 0 ? 13.6f * 13.6f
                                    : d2(tx0 + static_cast<int>(rng() % (tx1 - tx0 + 1)), ty0 + static_cast<int>(rng() % (ty1 - ty0 + 1)));
    for (kernels::Isa isa : kernels::supported_isas()) {
      uint32_t masks[kTiles];
      std::fill(masks, masks + kTiles, 0xDEADBEEFu);
      kernels::kernels_for(isa).tile_reach(x0, y0, x1, y1, reach2, tx0, tx1, ty0, ty1, masks);
      for (int ty = ty0; ty <= ty1; ++ty)
        for (int tx = 0; tx < 32; ++tx) {
          const bool want = tx >= tx0 && tx <= tx1 && d2(tx, ty) <= reach2;
          ASSERT_EQ((masks[ty - ty0] >> tx & 1u) != 0, want)
              << kernels::isa_name(isa) << ": segment " << i << " tile (" << tx << ", " << ty << ")";
          if (isa == kernels::Isa::kScalar && tx >= tx0 && tx <= tx1) (want ? kept : dropped)++;
        }
      for (int ty = ty1 + 1; ty < kTiles; ++ty) ASSERT_EQ(masks[ty - ty0], 0xDEADBEEFu) << "wrote past its rows";
    }
  }
  EXPECT_GT(kept, 1000);  // both answers are exercised
  EXPECT_GT(dropped, 1000);
}

// RoadScene::draw evaluates a segment in a tile only over the rows
// road::segment_rows gives for its row extent in the raster, less the tile's
// first row; every row of the tile outside them must have zero coverage on
// every ISA (the kernel sees the tile's coordinates), or the raster changes.
// Segments at every slope near and across tiles all over the raster, many
// with an end exactly at the reach from a pixel row (the line's half width
// plus half a pixel), where the margin counts.
TEST(RoadIndex, SegmentRowsHoldEveryLitRow) {
  constexpr int T = kernels::kTile, kTiles = raster::kSize / T;
  const float half_width = 0.5f * raster::kRoadLineWidthPixels, reach = half_width + 0.5f;
  std::mt19937 rng(43);
  std::uniform_real_distribution<float> pos(-4.f, T + 4.f), len(-12.f, 12.f);
  long in_range = 0, rows_total = 0;
  for (int i = 0; i < 6000; ++i) {
    const int tx = static_cast<int>(rng() % kTiles), ty = static_cast<int>(rng() % kTiles);
    const float ox = static_cast<float>(tx * T), oy = static_cast<float>(ty * T);
    float x0 = ox + pos(rng), y0 = oy + pos(rng);
    const bool flat = i % 3 == 0, dot = i % 29 == 0;
    if (i % 2 == 0) y0 = oy + static_cast<float>(static_cast<int>(rng() % (T + 4)) - 2) + (i % 4 == 0 ? reach : -reach);
    const float x1 = dot ? x0 : x0 + len(rng), y1 = dot || flat ? y0 : y0 + len(rng);
    const auto [r0, r1] = road::segment_rows(std::min(y0, y1), std::max(y0, y1));
    const int row0 = std::max(0, r0 - ty * T), row1 = std::min(T, r1 - ty * T);
    for (kernels::Isa isa : kernels::supported_isas()) {
      alignas(64) float cov[T * T] = {};
      kernels::kernels_for(isa).tile_segment(cov, 0, T, x0 - ox, y0 - oy, x1 - ox, y1 - oy, half_width);
      for (int row = 0; row < T; ++row) {
        if (row >= row0 && row < row1) continue;
        for (int col = 0; col < T; ++col)
          ASSERT_EQ(cov[row * T + col], 0.f) << kernels::isa_name(isa) << ": segment " << i << " (" << x0 << ", " << y0 << ")-(" << x1 << ", "
                                             << y1 << ") lights row " << row << " of tile (" << tx << ", " << ty << ") outside [" << row0
                                             << ", " << row1 << ")";
      }
    }
    in_range += std::max(0, row1 - row0);
    rows_total += T;
  }
  EXPECT_LT(in_range * 2, rows_total);  // the range cuts rows: horizontal lines light two or three of a tile's sixteen
}

// The greedy merge asks road::ChordSleeve before within_chord; a yes from the
// sleeve skips within_chord, so it must never say yes where within_chord says
// no (the segments, and every raster, would change). Long polylines with
// noise below, at and above the tolerance, bends, points sliding back or past
// the end, repeated points and large coordinates; every end is asked, merged
// or not. The sleeve must also answer most of the chords that are within, or
// the merge is quadratic again.
TEST(RoadIndex, ChordSleeveNeverCertifiesAChordWithinChordRejects) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> unit(-1.f, 1.f);
  constexpr int kPoints = 60;
  long within = 0, certified = 0, asked = 0;
  for (int trial = 0; trial < 20000; ++trial) {
    float gx[kPoints], gy[kPoints];
    const float scale = trial % 4 == 0 ? 5000.f : 200.f;
    const float x0 = scale * unit(rng), y0 = scale * unit(rng), h = 3.2f * unit(rng);
    const float noise = road::kMergeToleranceM * std::array<float, 5>{0.f, 0.3f, 0.98f, 1.05f, 2.f}[trial % 5];
    const float bend = trial % 7 == 0 ? 2e-4f * unit(rng) : 0.f, step = trial % 11 == 0 ? 0.05f : 1.f;
    float heading = h, x = x0, y = y0;
    for (int p = 0; p < kPoints; ++p) {
      const float back = trial % 13 == 0 && p % 9 == 4 ? -1.5f : 1.f;  // now and then a point behind the last
      const float along = trial % 17 == 0 && p % 5 == 2 ? 0.f : step * back, across = noise * unit(rng);
      heading += bend;
      x += along * std::cos(heading);
      y += along * std::sin(heading);
      gx[p] = x - across * std::sin(heading);
      gy[p] = y + across * std::cos(heading);
    }
    for (uint32_t a : {0u, 7u}) {
      road::ChordSleeve sleeve(gx, gy, a);
      for (uint32_t b = a + 2; b < kPoints; ++b) {
        sleeve.add(b - 1);
        const bool exact = road::within_chord(gx, gy, a, b), sure = sleeve.certainly_within(b);
        ASSERT_TRUE(!sure || exact) << "trial " << trial << " chord " << a << " .. " << b << ": the sleeve certified a chord within_chord rejects";
        ++asked;
        within += exact;
        certified += sure;
      }
    }
  }
  EXPECT_GT(within, asked / 10);
  EXPECT_GT(certified, within * 9 / 10) << "the sleeve answers too few of the chords that are within";
}

TEST_F(Raster, OneRoadIndexPerSceneForEveryTargetAndPerturbation) {
  const auto bs = batches();
  const AgentBatch& b = bs.front();
  ASSERT_GT(b.size(), 2);
  std::map<std::pair<uint32_t, uint32_t>, const RoadScene*> seen;
  for (const char* p : {"original", "late_detection", "noisy_heading", "map_dropout"})
    for (int s = 0; s < b.size(); ++s) {
      const auto key = std::make_pair(b.refs[static_cast<std::size_t>(s)].shard, b.refs[static_cast<std::size_t>(s)].scene);
      const RoadScene* r = road_scene(b, s).get();
      const auto [it, inserted] = seen.emplace(key, r);
      EXPECT_EQ(it->second, r) << p << " slot " << s << ": the scene's road index was rebuilt";
    }
  EXPECT_LT(seen.size(), static_cast<std::size_t>(b.size())) << "targets share scenes";
}

// The cache evicts the least recently used index, builds each one once
// however many threads ask at the same time, keeps what a caller holds valid
// after eviction, and never serves a freed shard's index for a new one.
TEST_F(Raster, RoadSceneCacheEvictsTheLeastRecentlyUsedAndBuildsOnce) {
  const auto shard = Shard::open(list_shards({dir_->file("d")}).front());
  ASSERT_GE(shard->num_scenes(), 4u);
  RoadSceneCache cache(2);
  const auto a = cache.get(shard, 0);
  cache.get(shard, 1);
  EXPECT_EQ(cache.get(shard, 0), a) << "a hit returns the built index";
  cache.get(shard, 2);  // evicts scene 1, the least recently used
  EXPECT_EQ(cache.size(), 2u);
  EXPECT_EQ(cache.builds(), 3u);
  EXPECT_EQ(cache.get(shard, 0), a);
  EXPECT_EQ(cache.builds(), 3u) << "scene 0 was used more recently than scene 1";
  cache.get(shard, 1);
  EXPECT_EQ(cache.builds(), 4u) << "scene 1 was evicted";
  cache.get(shard, 3);  // evicts scene 0
  EXPECT_EQ(a->num_features(), RoadScene(*shard, 0).num_features()) << "a held index outlives its eviction";

  RoadSceneCache shared(8);
  tbb::parallel_for(0, 64, [&](int i) { shared.get(shard, static_cast<uint32_t>(i % 4)); });
  EXPECT_EQ(shared.builds(), 4u) << "each scene built once whatever the threads";

  RoadSceneCache fresh(8);
  auto first = Shard::open(list_shards({dir_->file("d")}).front());
  const int segments = fresh.get(first, 0)->num_segments();
  first.reset();  // its address may now be reused by the next shard opened
  const auto again = Shard::open(list_shards({dir_->file("d")}).front());
  EXPECT_EQ(fresh.get(again, 0)->num_segments(), segments);
  EXPECT_EQ(fresh.builds(), 2u) << "an index of a freed shard is rebuilt, never reused";
}

TEST_F(Raster, MapPerturbationsReachTheRoadChannels) {
  const auto bs = batches();
  const AgentBatch& b = bs.front();
  SceneContext ctx;
  std::vector<float> orig(raster::kFloats), out(raster::kFloats);
  const auto road_ink = [](const std::vector<float>& r) {
    double s = 0;
    for (std::size_t i = 0; i < raster::kRoadChannels * raster::kPixels; ++i) s += r[i];
    return s;
  };
  ModelInput in(b.capacity());
  build_model_input(b, parse_perturbation("original"), 0, in);
  rasterize(in, 0, RasterBackend::kEmbree, ctx, orig.data());
  ASSERT_GT(road_ink(orig), 100.0);
  build_model_input(b, parse_perturbation("missing_road"), 0, in);
  rasterize(in, 0, RasterBackend::kEmbree, ctx, out.data());
  EXPECT_EQ(road_ink(out), 0.0);
  // Boxes are untouched by map perturbations.
  EXPECT_EQ(0, std::memcmp(orig.data() + raster::kRoadChannels * raster::kPixels, out.data() + raster::kRoadChannels * raster::kPixels,
                           (raster::kFloats - raster::kRoadChannels * raster::kPixels) * sizeof(float)));
  build_model_input(b, parse_perturbation("map_dropout:fraction=1"), 0, in);
  rasterize(in, 0, RasterBackend::kEmbree, ctx, out.data());
  EXPECT_EQ(road_ink(out), 0.0);
  build_model_input(b, parse_perturbation("map_dropout:fraction=0"), 0, in);
  rasterize(in, 0, RasterBackend::kEmbree, ctx, out.data());
  EXPECT_EQ(0, std::memcmp(orig.data(), out.data(), raster::kFloats * sizeof(float)));
  build_model_input(b, parse_perturbation("map_dropout:fraction=0.5"), 0, in);
  rasterize(in, 0, RasterBackend::kEmbree, ctx, out.data());
  EXPECT_LT(road_ink(out), 0.8 * road_ink(orig));
  EXPECT_GT(road_ink(out), 0.2 * road_ink(orig));
}

TEST_F(Raster, BadGeometryIsSkippedAndCountedNeverACrash) {
  testing::TempDir dir;
  constexpr float kNanMarker = 4242.5f;  // patched to NaN in the file below
  std::vector<MapPoint> pts = {{-10, 2, 0}, {-10, 2, 0}, {-5, 2, 0}, {kNanMarker, 2, 0}, {5, 2, 0}, {1e9f, 2, 0}, {10, 2, 0}};
  Scene s = line_scene(pts);
  MapFeature dot;  // a one-point polyline (not a stop sign)
  dot.id = 8;
  dot.kind = MapKind::kLane;
  dot.points = {{3, -3, 0}};
  s.map.push_back(dot);
  MapFeature tiny;  // every segment zero length
  tiny.id = 9;
  tiny.kind = MapKind::kRoadEdge;
  tiny.points = {{6, 6, 0}, {6, 6, 0}, {6, 6, 0}};
  s.map.push_back(tiny);
  write_dataset(dir.file("bad"), 1, [&](uint64_t) { return s; }, DatasetWriteOptions{});
  const std::string path = list_shards({dir.file("bad")}).front();
  auto bytes = testing::read_bytes(path);
  const float nan = std::nanf("");
  int patched = 0;
  for (std::size_t i = 0; i + 4 <= bytes.size(); ++i) {
    float v;
    std::memcpy(&v, &bytes[i], 4);
    if (v == kNanMarker) {
      std::memcpy(&bytes[i], &nan, 4);
      ++patched;
    }
  }
  ASSERT_EQ(patched, 1);
  testing::write_bytes(path, bytes);
  const auto sh = Shard::open(path, Verify::kStructure);  // full verification would reject the NaN
  AgentBatch b(1);
  b.push(sh, 0);
  const auto held = road_scene(b, 0);
  const RoadScene& road = *held;
  EXPECT_EQ(road.skipped_points(), 2u) << "the NaN and the far point";
  EXPECT_GE(road.degenerate_segments(), 3u);  // the repeated point, the dot, the collapsed edge
  ModelInput in(1);
  build_model_input(b, parse_perturbation("original"), 0, in);
  SceneContext ctx;
  std::vector<float> out(raster::kFloats);
  for (RasterBackend backend : {RasterBackend::kEmbree, RasterBackend::kOpenCv, RasterBackend::kOpenCvAA}) {
    rasterize(in, 0, backend, ctx, out.data());
    double ink = 0;
    for (float v : out) {
      ASSERT_TRUE(std::isfinite(v));
      ink += v;
    }
    EXPECT_GT(ink, 10.0) << raster_backend_name(backend);
  }
  // The dot and the collapsed edge are drawn (as dots) by the Embree rasteriser.
  rasterize(in, 0, RasterBackend::kEmbree, ctx, out.data());
  const auto at = [&](float x, float y) {
    const int col = static_cast<int>(std::lround(raster::to_col(x))), row = static_cast<int>(std::lround(raster::to_row(y)));
    return out[static_cast<std::size_t>(row) * raster::kSize + col] + out[raster::kPixels + static_cast<std::size_t>(row) * raster::kSize + col];
  };
  EXPECT_GT(at(3 - in.frame[0].x0, -3 - in.frame[0].y0), 0.f);
  std::vector<NearSegment> a, c;
  nearest_segments(in, 0, 60.f, SegmentQuery::kEmbree, a);
  nearest_segments(in, 0, 60.f, SegmentQuery::kScan, c);
  ASSERT_EQ(a.size(), c.size());
}

TEST_F(Raster, EmbreeSegmentQueryEqualsTheScan) {
  std::size_t compared = 0;
  for (const AgentBatch& b : batches())
    for (const char* p : {"original", "noisy_heading", "map_dropout", "missing_road", "late_detection"}) {
      ModelInput in(b.capacity());
      build_model_input(b, parse_perturbation(p), 0, in);
      std::vector<NearSegment> a, c;
      for (int s = 0; s < b.size(); ++s) {
        if (!in.observed(s)) continue;
        for (float radius : {5.f, 60.f, 150.f}) {
          nearest_segments(in, s, radius, SegmentQuery::kEmbree, a);
          nearest_segments(in, s, radius, SegmentQuery::kScan, c);
          ASSERT_EQ(a.size(), c.size()) << p << " slot " << s << " radius " << radius;
          for (std::size_t i = 0; i < a.size(); ++i) {
            ASSERT_EQ(a[i].feature, c[i].feature);
            ASSERT_EQ(a[i].point, c[i].point);
            ASSERT_EQ(a[i].d2, c[i].d2);
          }
          compared += a.size();
          // A limit keeps the nearest: the full list's head, in its order.
          for (std::size_t limit : {std::size_t{0}, std::size_t{1}, std::size_t{7}, a.size()}) {
            nearest_segments(in, s, radius, SegmentQuery::kEmbree, c, limit);
            ASSERT_EQ(c.size(), std::min(limit, a.size())) << p << " slot " << s << " limit " << limit;
            for (std::size_t i = 0; i < c.size(); ++i) {
              ASSERT_EQ(c[i].feature, a[i].feature);
              ASSERT_EQ(c[i].point, a[i].point);
              ASSERT_EQ(c[i].x0, a[i].x0);
              ASSERT_EQ(c[i].y1, a[i].y1);
            }
          }
        }
      }
    }
  EXPECT_GT(compared, 1000u);
}

TEST(RasterBackend, NamesRoundTripAndNonsenseIsNamed) {
  for (RasterBackend b : {RasterBackend::kEmbree, RasterBackend::kOpenCv, RasterBackend::kOpenCvAA})
    EXPECT_EQ(parse_raster_backend(raster_backend_name(b)), b);
  try {
    parse_raster_backend("cairo");
    FAIL();
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("--raster"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("cairo"), std::string::npos);
  }
}

}  // namespace
}  // namespace trajrobust
