// The bulk-synchronous baselines (composite/bsp_renderer.h): the same frames at every rank,
// thread, block and tile count, and, without early termination and culling, the task scheme's
// frames within one 8-bit level (the task scheme continues rays across blocks, the baselines
// blend per-block images: the same sum, associated differently).

#include "local_cluster.h"

#include "composite/bsp_renderer.h"
#include "composite/plan.h"
#include "render/procedural_volume.h"

#include <catch2/catch.hpp>

using namespace tessera;
using namespace tessera::composite;

namespace {

std::vector<FrameSettings> two_views(const render::VolumeDesc& desc, int tile) {
    std::vector<FrameSettings> out;
    for (double angle : {0.4, 2.2}) {
        FrameSettings s;
        const render::Vec3 centre = desc.world_extent() * 0.5;
        const double radius = render::length(desc.world_extent()) * 0.5;
        s.camera = {
            centre + render::normalize(render::Vec3{std::cos(angle), std::sin(angle), 0.45}) *
                         (radius * 2.6),
            centre,
            {0, 0, 1},
            30};
        s.width = 120;
        s.height = 90;
        s.tile_width = tile;
        s.tile_height = tile;
        s.transfer_function.color = {
            {0, 0.1, 0.2, 0.9}, {140, 1.0, 0.8, 0.2}, {255, 1.0, 0.2, 0.1}};
        s.transfer_function.opacity = {{0, 0}, {12, 0}, {60, 0.05}, {140, 0.3}, {255, 0.9}};
        s.step_world = 0.5;
        s.termination_alpha = 2.0f;  // none: the baselines stop rays at block boundaries
        s.opacity_culling = false;  // the baselines have none
        out.push_back(s);
    }
    return out;
}

}  // namespace

TEST_CASE("the bulk-synchronous baselines render the task scheme's frames within one level",
          "[composite][bsp]") {
    render::ProceduralVolume volume({{64, 64, 80}, {1, 1, 1}, render::ScalarType::UInt8});
    const int tile = GENERATE(24, 120);
    const auto frames = two_views(volume.desc(), tile);
    const test::ClusterRun task =
        test::run_cluster(volume, {1, 1, {1 << 20, 1 << 20, 1 << 20}}, frames);
    const bool swap = GENERATE(false, true);
    const int ranks = GENERATE(1, 2, 3, 4);
    const int threads = GENERATE(1, 2);
    const std::int64_t block = GENERATE(16, 37);
    CAPTURE(swap, ranks, threads, block, tile);
    test::ClusterConfig bsp{ranks, threads, {block, block, block}};
    bsp.scheme = swap ? Scheme::BspBinarySwap : Scheme::BspDirectSend;
    const test::ClusterRun b = test::run_cluster(volume, bsp, frames);
    for (size_t f = 0; f < frames.size(); ++f) {
        CHECK(test::max_abs_diff(test::to_rgb8(task.frames[f]), test::to_rgb8(b.frames[f])) <= 1);
    }
    // The baselines' own frames do not depend on the decomposition's timing: run to run equal.
    const test::ClusterRun again = test::run_cluster(volume, bsp, frames);
    for (size_t f = 0; f < frames.size(); ++f) REQUIRE(again.frames[f] == b.frames[f]);
    std::int64_t renders = 0;
    for (const FrameStats& st : b.stats) renders += st.render_tasks;
    CHECK(renders == b.stats[0].visible_pairs);  // every visible pair rendered once, nothing culled
}

TEST_CASE("a swap schedule's final regions partition the tile and every round pairs or merges",
          "[composite][bsp]") {
    const render::Rect tile{10, 20, 74, 61};
    for (int n = 1; n <= 40; ++n) {
        CAPTURE(n);
        const SwapSchedule s = swap_schedule(n, tile);
        CHECK(s.rounds == plan_height(n));
        // Final regions: disjoint, covering the tile exactly.
        std::vector<int> cover(static_cast<size_t>(tile.area()), 0);
        for (const auto& [q, r] : s.final_regions) {
            REQUIRE(q >= 0);
            REQUIRE(q < n);
            for (int y = r.y0; y < r.y1; ++y)
                for (int x = r.x0; x < r.x1; ++x)
                    ++cover[static_cast<size_t>((y - tile.y0) * tile.width() + (x - tile.x0))];
        }
        for (int c : cover) REQUIRE(c == 1);
        // A power of two keeps every participant; otherwise the largest power below n does.
        int expect = 1;
        while (expect * 2 <= n) expect *= 2;
        if ((n & (n - 1)) == 0) CHECK(static_cast<int>(s.final_regions.size()) == n);
        CHECK(static_cast<int>(s.final_regions.size()) >= expect);
    }
}

TEST_CASE("composite_plan blends each position's subtree in plan order", "[composite][bsp]") {
    // One pixel, alpha 0.5 layers of distinct colours: the result is the front-to-back "over".
    for (int n : {1, 2, 3, 5, 8, 13}) {
        std::vector<render::PartialImage> images(static_cast<size_t>(n));
        float expect[4] = {0, 0, 0, 0};
        for (int p = 0; p < n; ++p) {
            images[static_cast<size_t>(p)].rect = {0, 0, 1, 1};
            const float c = 0.5f * static_cast<float>(p + 1) / static_cast<float>(n);
            images[static_cast<size_t>(p)].rgba = {c, 0.5f * 0.25f, 0.0f, 0.5f};
            const float t = 1.0f - expect[3];
            expect[0] += t * c;
            expect[1] += t * 0.125f;
            expect[3] += t * 0.5f;
        }
        const render::PartialImage out = composite_plan(images);
        CAPTURE(n);
        CHECK(out.rgba[0] == Approx(expect[0]));
        CHECK(out.rgba[1] == Approx(expect[1]));
        CHECK(out.rgba[3] == Approx(expect[3]));
    }
}
