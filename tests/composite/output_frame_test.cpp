// The output rank's frame (composite/output_frame.h): each tile written once a frame, whole or in
// pieces, into pages that still hold an earlier frame, and from a window that does too.
#include "composite/output_frame.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <stdexcept>

using namespace tessera;
using namespace tessera::composite;
using render::PartialImage;
using render::Rect;

namespace {

constexpr int kWidth = 10, kHeight = 6;
constexpr float kStale = 7.0f;  // what earlier frames left in the window and in recycled pages

// A one-rank transport with a window that is never zeroed, as MpiTransport's is not: only the
// frame-buffer calls do anything.
class WindowTransport : public Transport {
  public:
    bool with_window = true;
    std::vector<float> window = std::vector<float>(size_t(kWidth) * kHeight * 4, kStale);
    int open_frame = -1, syncs = 0;

    int rank() const override { return 0; }
    int num_ranks() const override { return 1; }
    void set_handler(Handler) override {}
    void clear_handler() override {}
    void send(int, Message&&) override { throw std::logic_error("no peers"); }
    std::vector<std::vector<std::byte>> all_gather(const std::vector<std::byte>& mine) override {
        return {mine};
    }
    void abort_job(const std::string&, int) override {}
    bool job_failed() const override { return false; }
    TransportStats stats() const override { return {}; }
    void drain() override {}
    float* open_frame_buffer(int frame, int, int) override {
        if (!with_window) return nullptr;
        open_frame = frame;
        return window.data();
    }
    void sync_frame_buffer(int frame) override {
        CHECK(frame == open_frame);
        ++syncs;
    }
    void close_frame_buffer(int frame) override {
        CHECK(frame == open_frame);
        open_frame = -1;
    }
    // A peer's put: `value` over `r`.
    void put(const Rect& r, float value) {
        for (int y = r.y0; y < r.y1; ++y)
            for (int x = r.x0; x < r.x1; ++x)
                for (int c = 0; c < 4; ++c)
                    window[(size_t(y) * kWidth + size_t(x)) * 4 + c] = value;
    }
};

// Two tiles side by side over the top 4 rows, one below over the bottom 2.
const std::vector<Rect> kTiles = {{0, 0, 5, 4}, {5, 0, 10, 4}, {0, 4, 10, 6}};

PartialImage filled(Rect r, float value) {
    PartialImage image(r);
    std::fill(image.rgba.begin(), image.rgba.end(), value);
    return image;
}

float at(const std::vector<float>& rgba, int x, int y) {
    return rgba[(size_t(y) * kWidth + size_t(x)) * 4];
}

// Every pixel of `rgba`: `value` inside `r`, 0 elsewhere.
void check_only(const std::vector<float>& rgba, const std::vector<std::pair<Rect, float>>& parts) {
    REQUIRE(rgba.size() == size_t(kWidth) * kHeight * 4);
    for (int y = 0; y < kHeight; ++y) {
        for (int x = 0; x < kWidth; ++x) {
            float expected = 0.0f;
            for (const auto& [r, v] : parts) {
                if (x >= r.x0 && x < r.x1 && y >= r.y0 && y < r.y1) expected = v;
            }
            CAPTURE(x, y);
            CHECK(at(rgba, x, y) == expected);
        }
    }
}

}  // namespace

TEST_CASE("a frame written over a recycled one holds only its own tiles, zero elsewhere",
          "[composite][output_frame]") {
    WindowTransport transport;
    transport.with_window = GENERATE(true, false);
    OutputFrame out;
    // Frame 0 fills every pixel; its buffer comes back for frame 1.
    out.open(transport, 0, kWidth, kHeight, kTiles);
    for (int t = 0; t < 3; ++t) out.copy(t, filled(kTiles[size_t(t)], kStale));
    std::vector<float> first = out.close();
    check_only(first, {{{0, 0, kWidth, kHeight}, kStale}});
    out.recycle(std::move(first));
    // Frame 1: tile 0 is cropped to a part of it, tile 1 is cleared, tile 2 never arrives.
    out.open(transport, 1, kWidth, kHeight, kTiles);
    out.copy(0, filled({1, 1, 3, 3}, 0.5f));
    out.clear(1);
    const std::vector<float> second = out.close();
    check_only(second, {{{1, 1, 3, 3}, 0.5f}});
    CHECK(second.data() != nullptr);
}

TEST_CASE("placed tiles are read from the window, the window's stale pixels never",
          "[composite][output_frame]") {
    WindowTransport transport;
    OutputFrame out;
    out.open(transport, 4, kWidth, kHeight, kTiles);
    REQUIRE(out.is_window());
    transport.put({6, 1, 9, 2}, 0.25f);  // tile 1's cropped image
    out.placed(1, {6, 1, 9, 2});
    out.placed(2, Rect{});  // a tile that came out empty: no pixels put
    out.copy(0, filled({0, 0, 5, 4}, 1.0f));
    CHECK(transport.syncs == 1);  // the empty one needs no sync
    const std::vector<float> rgba = out.close();
    check_only(rgba, {{{6, 1, 9, 2}, 0.25f}, {{0, 0, 5, 4}, 1.0f}});
    CHECK(transport.open_frame == -1);
}

TEST_CASE("tiles in pieces are written over the cleared tile", "[composite][output_frame]") {
    WindowTransport transport;
    OutputFrame out;
    out.open(transport, 0, kWidth, kHeight, kTiles);
    out.clear(2);
    out.copy(2, filled({0, 4, 4, 6}, 0.5f), OutputFrame::Part::Piece);
    transport.put({6, 5, 10, 6}, 0.75f);
    out.placed(2, {6, 5, 10, 6}, OutputFrame::Part::Piece);
    const std::vector<float> rgba = out.close();
    check_only(rgba, {{{0, 4, 4, 6}, 0.5f}, {{6, 5, 10, 6}, 0.75f}});
}

TEST_CASE("a buffer is prepared for the next frame once, and only while none came back",
          "[composite][output_frame]") {
    WindowTransport transport;
    transport.with_window = false;
    auto fill_all = [](OutputFrame& out, float value) {
        for (int t = 0; t < 3; ++t) out.copy(t, filled(kTiles[size_t(t)], value));
    };
    SECTION("the first frames: frame 1 is written into the buffer prepared during frame 0") {
        OutputFrame out;
        // Frame 0's buffer stays with the caller (an image writer).
        out.open(transport, 0, kWidth, kHeight, kTiles);
        CHECK(out.spare_data() == nullptr);
        out.prepare_next(kWidth, kHeight);
        const float* prepared = out.spare_data();
        REQUIRE(prepared != nullptr);
        fill_all(out, kStale);
        const std::vector<float> first = out.close();
        CHECK(first.data() != prepared);
        out.open(transport, 1, kWidth, kHeight, kTiles);
        CHECK(out.spare_data() == nullptr);
        out.prepare_next(kWidth, kHeight);
        CHECK(out.spare_data() == nullptr);  // at most once
        out.copy(0, filled({1, 1, 3, 3}, 0.5f));
        std::vector<float> second = out.close();
        CHECK(second.data() == prepared);
        check_only(second, {{{1, 1, 3, 3}, 0.5f}});
        const float* handed_back = second.data();
        out.recycle(std::move(second));
        CHECK(out.spare_data() == handed_back);
        out.open(transport, 2, kWidth, kHeight, kTiles);
        fill_all(out, 0.25f);
        const std::vector<float> third = out.close();
        CHECK(third.data() == handed_back);
        check_only(third, {{{0, 0, kWidth, kHeight}, 0.25f}});
    }
    SECTION("once a buffer came back, the caller's buffers come back: nothing is prepared") {
        OutputFrame out;
        out.open(transport, 0, kWidth, kHeight, kTiles);
        fill_all(out, 1.0f);
        std::vector<float> first = out.close();
        out.recycle(std::move(first));
        out.open(transport, 1, kWidth, kHeight, kTiles);
        CHECK(out.spare_data() == nullptr);
        out.prepare_next(kWidth, kHeight);
        CHECK(out.spare_data() == nullptr);
        fill_all(out, 1.0f);
        check_only(out.close(), {{{0, 0, kWidth, kHeight}, 1.0f}});
    }
    SECTION("a handed-back buffer of another size is not kept") {
        OutputFrame out;
        out.recycle(std::vector<float>(size_t(kWidth) * kHeight * 4 * 2, kStale));
        REQUIRE(out.spare_data() != nullptr);
        out.open(transport, 0, kWidth, kHeight, kTiles);
        CHECK(out.spare_data() == nullptr);
        fill_all(out, 0.5f);
        check_only(out.close(), {{{0, 0, kWidth, kHeight}, 0.5f}});
    }
}
