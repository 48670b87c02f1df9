#include "local_cluster.h"

#include "render/procedural_volume.h"
#include "render/raw_volume.h"

#include <catch2/catch.hpp>

#include <filesystem>
#include <memory>

using namespace tessera;
using namespace tessera::composite;
using render::Vec3;
using test::ClusterRun;

namespace {

using test::jet_tf;

render::TransferFunction brain_tf() {
    // configs/tf_brain.json, opacity per voxel (0.5 mm).
    render::TransferFunction tf;
    const double p[][5] = {{0, 0, 0, 0, 0},           {45, 0, 0, 0, 0},
                           {60, .5, .2, .15, 0},      {75, .85, .35, .25, .006},
                           {90, .95, .5, .35, .02},   {100, .95, .65, .45, .03},
                           {108, .75, .75, .65, .05}, {118, .7, .75, .8, .12},
                           {130, .7, .75, .8, .2},    {255, .7, .75, .8, .2}};
    for (const auto& q : p) {
        tf.color.push_back({q[0], q[1], q[2], q[3]});
        tf.opacity.push_back({q[0], q[4]});
    }
    tf.unit_distance = 0.5;
    return tf;
}

// The Colin27 brain (scripts/fetch_brain.sh).
render::RawVolume brain_volume() {
    const std::string path = TESSERA_BRAIN_RAW;
    if (!std::filesystem::exists(path)) {
        FAIL("missing " << path
                        << "; run scripts/fetch_brain.sh first (the README's test command does)");
    }
    return render::RawVolume(path, {{301, 370, 316}, {0.5, 0.5, 0.5}, render::ScalarType::UInt8});
}

FrameSettings settings_for(const render::VolumeDesc& desc, Vec3 eye_dir, double distance_factor,
                           int width, int height, render::TransferFunction tf, double step_voxels) {
    FrameSettings s;
    Vec3 extent = desc.world_extent();
    Vec3 centre = extent * 0.5;
    double radius = render::length(extent) * 0.5;
    s.camera = {
        centre + render::normalize(eye_dir) * (radius * distance_factor), centre, {0, 0, 1}, 30};
    s.width = width;
    s.height = height;
    s.tile_width = width;
    s.tile_height = height;
    s.transfer_function = std::move(tf);
    double min_spacing = std::min({desc.spacing.x, desc.spacing.y, desc.spacing.z});
    s.step_world = step_voxels * min_spacing;
    s.termination_alpha = 2.0f;  // off: the exact comparison needs no early termination
    s.opacity_culling = false;  // likewise
    return s;
}

struct Case {
    render::Index3 block_size;
    int tile_w, tile_h;
    int ranks, threads;
};

void check_decompositions(const render::VolumeSource& source, const FrameSettings& base,
                          const std::vector<Case>& cases, int tolerance) {
    const render::Index3 whole{1 << 20, 1 << 20, 1 << 20};
    ClusterRun reference = test::run_cluster(source, {1, 1, whole}, base);
    auto ref = test::to_rgb8(reference.rgba);
    std::int64_t lit = 0;
    for (auto v : ref) lit += v > 8;
    REQUIRE(lit > static_cast<std::int64_t>(ref.size() / 50));  // the picture is not empty
    for (const Case& c : cases) {
        FrameSettings s = base;
        if (c.tile_w > 0) {
            s.tile_width = c.tile_w;
            s.tile_height = c.tile_h;
        }
        ClusterRun run = test::run_cluster(source, {c.ranks, c.threads, c.block_size}, s);
        CAPTURE(c.block_size[0], c.block_size[1], c.block_size[2], s.tile_width, s.tile_height,
                c.ranks, c.threads);
        REQUIRE(test::max_abs_diff(ref, test::to_rgb8(run.rgba)) <= tolerance);
    }
}

std::vector<Case> sweep(std::int64_t full) {
    std::vector<Case> cases;
    for (std::int64_t bs : {full, std::int64_t(64), std::int64_t(37)}) {
        for (auto tile : {std::pair{0, 0}, std::pair{128, 128}, std::pair{61, 47}}) {
            for (int ranks : {1, 3, 4}) {
                for (int threads : {1, 2}) {
                    cases.push_back({{bs, bs, bs}, tile.first, tile.second, ranks, threads});
                }
            }
        }
    }
    return cases;
}

}  // namespace

TEST_CASE(
    "the procedural frame is seam-free and the same for every block, tile, rank and thread count",
    "[composite][frame_renderer]") {
    render::ProceduralVolume volume({{96, 96, 128}, {1, 1, 1}, render::ScalarType::UInt8});
    auto where = GENERATE(as<double>{}, 2.6, 0.3);  // outside, and inside the volume
    FrameSettings base =
        settings_for(volume.desc(), {1.0, 0.6, 0.45}, where, 160, 120, jet_tf(), 0.5);
    CAPTURE(where);
    check_decompositions(volume, base, sweep(1 << 20), 1);
}

TEST_CASE("the brain frame is seam-free for every block, tile and rank count",
          "[composite][frame_renderer]") {
    render::RawVolume volume = brain_volume();
    auto where = GENERATE(as<double>{}, 3.86, 0.25);
    FrameSettings base =
        settings_for(volume.desc(), {1.0, 0.3, 0.36}, where, 128, 96, brain_tf(), 0.5);
    CAPTURE(where);
    std::vector<Case> cases;
    for (const Case& c : sweep(1 << 20)) {
        if (c.threads == 2 && c.ranks != 3) continue;  // keep the brain sweep to a few seconds
        cases.push_back(c);
    }
    check_decompositions(volume, base, cases, 1);
}

TEST_CASE("with early termination and opacity culling on, frames agree within one level",
          "[composite][frame_renderer]") {
    // The defaults (termination_alpha = 0.99, culling on): a ray continues across blocks, tiles
    // and ranks, so it stops at the same sample in every decomposition, and culling skips only
    // what that ray would not reach.
    render::ProceduralVolume volume({{96, 96, 128}, {1, 1, 1}, render::ScalarType::UInt8});
    auto where = GENERATE(as<double>{}, 2.6, 0.3);
    FrameSettings base =
        settings_for(volume.desc(), {1.0, 0.6, 0.45}, where, 160, 120, jet_tf(), 0.5);
    base.termination_alpha = 0.99f;
    base.opacity_culling = true;
    CAPTURE(where);
    std::vector<Case> cases = sweep(1 << 20);
    cases.push_back({{16, 16, 16}, 37, 29, 7, 1});
    cases.push_back({{13, 29, 41}, 23, 61, 5, 2});
    check_decompositions(volume, base, cases, 1);
}

TEST_CASE(
    "the brain frame with the default termination and culling agrees within one level, "
    "shaded or not",
    "[composite][frame_renderer][shading]") {
    render::RawVolume volume = brain_volume();
    FrameSettings base =
        settings_for(volume.desc(), {1.0, 0.3, 0.36}, 3.86, 128, 96, brain_tf(), 0.5);
    base.termination_alpha = 0.99f;
    base.opacity_culling = true;
    base.shading.enabled = GENERATE(false, true);
    CAPTURE(base.shading.enabled);
    check_decompositions(volume, base,
                         {{{64, 64, 64}, 0, 0, 1, 2},
                          {{37, 37, 37}, 61, 47, 3, 1},
                          {{32, 32, 32}, 29, 31, 4, 2},
                          {{128, 128, 128}, 47, 53, 7, 1}},
                         1);
}

TEST_CASE("shaded frames are seam-free and agree within one level across blocks, tiles and ranks",
          "[composite][frame_renderer][shading]") {
    // The gradient is taken on the global lattice (the stencil reaches into the ghost layer), so
    // a block's edge changes no normal; a fixed light and the headlight, inside and outside.
    render::ProceduralVolume volume({{96, 96, 128}, {1, 1, 1}, render::ScalarType::UInt8});
    auto where = GENERATE(as<double>{}, 2.6, 0.3);
    auto fixed_light = GENERATE(false, true);
    FrameSettings base =
        settings_for(volume.desc(), {1.0, 0.6, 0.45}, where, 160, 120, jet_tf(), 0.5);
    base.termination_alpha = 0.99f;
    base.opacity_culling = true;
    base.shading.enabled = true;
    if (fixed_light) base.shading.light_direction = Vec3{-0.4, 0.2, -1.0};
    CAPTURE(where, fixed_light);
    std::vector<Case> cases;
    for (const Case& c : sweep(1 << 20)) {
        if (c.threads == 2 && c.ranks != 3) continue;
        cases.push_back(c);
    }
    cases.push_back({{16, 16, 16}, 37, 29, 7, 1});
    cases.push_back({{13, 29, 41}, 23, 61, 5, 2});
    check_decompositions(volume, base, cases, 1);
}

TEST_CASE("a volume that the transfer function makes transparent gives the background",
          "[composite][frame_renderer]") {
    render::ProceduralVolume volume({{40, 40, 40}, {1, 1, 1}, render::ScalarType::UInt8});
    render::TransferFunction tf = jet_tf();
    for (auto& p : tf.opacity) p.alpha = 0;
    FrameSettings s = settings_for(volume.desc(), {1, 1, 1}, 2.5, 64, 48, tf, 0.5);
    ClusterRun run = test::run_cluster(volume, {2, 2, {16, 16, 16}}, s);
    REQUIRE(run.rgba.size() == 64 * 48 * 4);
    for (float v : run.rgba) REQUIRE(v == 0.0f);
    for (const auto& st : run.stats) CHECK(st.render_tasks == 0);
}

TEST_CASE("frames are bit-identical run to run", "[composite][frame_renderer]") {
    render::ProceduralVolume volume({{64, 64, 80}, {1, 1, 1}, render::ScalarType::UInt8});
    FrameSettings s = settings_for(volume.desc(), {1, 0.5, 0.4}, 2.5, 96, 72, jet_tf(), 0.5);
    s.tile_width = 23;
    s.tile_height = 19;
    ClusterRun first = test::run_cluster(volume, {4, 2, {13, 13, 13}}, s);
    for (int repeat = 0; repeat < 4; ++repeat) {
        ClusterRun again = test::run_cluster(volume, {4, 2, {13, 13, 13}}, s);
        REQUIRE(again.rgba == first.rgba);
    }
}

TEST_CASE("an orbit of frames renders each frame with its own camera",
          "[composite][frame_renderer]") {
    render::ProceduralVolume volume({{48, 48, 64}, {1, 1, 1}, render::ScalarType::UInt8});
    FrameSettings s = settings_for(volume.desc(), {1, 0.5, 0.4}, 2.5, 64, 48, jet_tf(), 0.5);
    ClusterRun run = test::run_cluster(volume, {3, 1, {16, 16, 16}}, s, 3);
    ClusterRun single = test::run_cluster(volume, {1, 1, {1 << 20, 1 << 20, 1 << 20}}, s);
    REQUIRE(test::max_abs_diff(test::to_rgb8(single.rgba), test::to_rgb8(run.rgba)) <= 1);
}

TEST_CASE("opacity culling skips hidden blocks and keeps frames within one level",
          "[composite][frame_renderer]") {
    // An opaque transfer function: front blocks saturate the rays, so blocks behind them are
    // skipped. Rays stop at the sample where the alpha of the whole ray reaches the threshold,
    // whatever the decomposition, so frames agree with the single-block frame within one level.
    render::ProceduralVolume volume({{96, 96, 128}, {1, 1, 1}, render::ScalarType::UInt8});
    render::TransferFunction tf = jet_tf();
    for (auto& p : tf.opacity) p.alpha = p.x < 12 ? 0.0 : 1.0;
    FrameSettings base = settings_for(volume.desc(), {1.0, 0.6, 0.45}, 2.6, 160, 120, tf, 0.5);
    base.tile_width = 32;
    base.tile_height = 32;
    base.termination_alpha = 0.99f;
    ClusterRun reference = test::run_cluster(volume, {1, 1, {1 << 20, 1 << 20, 1 << 20}}, base);
    FrameSettings culled = base;
    culled.opacity_culling = true;
    culled.opacity_threshold = 0.99f;
    auto ranks = GENERATE(1, 3, 4);
    CAPTURE(ranks);
    ClusterRun run = test::run_cluster(volume, {ranks, 2, {16, 16, 16}}, culled);
    ClusterRun unculled = test::run_cluster(volume, {ranks, 2, {16, 16, 16}}, base);
    CHECK(test::max_abs_diff(test::to_rgb8(reference.rgba), test::to_rgb8(run.rgba)) <= 1);
    std::int64_t skipped = 0, samples = 0, samples_unculled = 0;
    for (const auto& st : run.stats) skipped += st.render_tasks_cancelled, samples += st.samples;
    for (const auto& st : unculled.stats) samples_unculled += st.samples;
    CHECK(skipped > 0);
    // Skipped blocks would only have met rays that stopped in front: nothing changes but work.
    CHECK(unculled.rgba == run.rgba);
    CHECK(samples == samples_unculled);
    // Which positions are skipped depends only on the rays: the same from run to run.
    ClusterRun again = test::run_cluster(volume, {ranks, 2, {16, 16, 16}}, culled);
    REQUIRE(again.rgba == run.rgba);
    std::int64_t skipped_again = 0;
    for (const auto& st : again.stats) skipped_again += st.render_tasks_cancelled;
    CHECK(skipped_again == skipped);
}
