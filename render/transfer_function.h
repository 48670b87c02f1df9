#pragma once
// A 1D transfer function: piecewise-linear colour and opacity over the scalar value, clamped to
// the first/last point outside the points' range (as VTK and ParaView do). Opacity is per
// `unit_distance` of world length (VTK's ScalarOpacityUnitDistance): a ray step of length d uses
// 1 - (1 - alpha)^(d / unit_distance). Colours are not premultiplied here; TransferLut is.

#include "render/math.h"

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace tessera::render {

struct ColorPoint {
    double x = 0;
    double r = 0, g = 0, b = 0;
};

struct OpacityPoint {
    double x = 0;
    double alpha = 0;
};

struct TransferFunction {
    std::vector<ColorPoint> color;
    std::vector<OpacityPoint> opacity;
    double unit_distance = 1.0;

    Vec3 color_at(double x) const;
    double opacity_at(double x) const;
    // Largest opacity over [lo, hi] (exact for the piecewise-linear function).
    double max_opacity(double lo, double hi) const;
    // Smallest and largest control-point value over both lists.
    double domain_lo() const;
    double domain_hi() const;
};

// Throws InputError naming `source` unless both lists are non-empty, x values non-decreasing and
// finite, colours and opacities in [0, 1] and unit_distance finite and > 0. The message names the
// offending list and index (e.g. "opacity[3] = 1.4; expected a value in [0, 1]").
void validate(const TransferFunction& tf, const std::string& source);

// True if both have the same points and unit distance (what a lookup table depends on).
bool same_transfer_function(const TransferFunction& a, const TransferFunction& b);

// The transfer function sampled for one ray step: premultiplied, opacity-corrected RGBA at
// kLutSize values evenly spaced over [domain_lo, domain_hi], looked up by nearest entry (values
// outside the domain take the end entries, matching the TF's clamping). Entries are rounded to
// half precision (11 significant bits; opacities below 2^-25 become 0) and kept both as floats
// and packed as four halves in 64 bits: the packed table is 32 KiB and fits the L1 cache, and
// one 64-bit gather fetches a whole entry. Every kernel reads the same values.
class TransferLut {
  public:
    static constexpr int kLutSize = 4096;

    TransferLut() = default;
    // step_world: ray step length in world units (> 0).
    TransferLut(const TransferFunction& tf, double step_world);

    float scale() const { return scale_; }
    float offset() const { return offset_; }
    // Entry index of a scalar value.
    int index(float value) const {
        float f = (value - offset_) * scale_ + 0.5f;
        // NaN fails both comparisons: it takes entry 0 rather than an undefined cast.
        f = !(f >= 0.f) ? 0.f : (f > float(kLutSize - 1) ? float(kLutSize - 1) : f);
        return static_cast<int>(f);
    }
    const std::array<float, 4>& entry(int i) const { return table_[static_cast<size_t>(i)]; }
    const float* data() const { return table_.front().data(); }
    // Entry i as halves r | g << 16 | b << 32 | a << 48.
    const std::uint64_t* packed() const { return packed_.data(); }
    // True if every entry that a sample with a value in [lo, hi] can use (with one entry of
    // margin for interpolation rounding) has zero opacity. O(1).
    bool is_transparent(float lo, float hi) const;

  private:
    std::vector<std::array<float, 4>> table_;
    std::vector<std::uint64_t> packed_;
    std::vector<std::int32_t> opaque_prefix_;  // count of entries with alpha > 0 in [0, i)
    float scale_ = 1, offset_ = 0;
};

}  // namespace tessera::render
