#include "render/transfer_function.h"

#include "render/detail/half.h"
#include "runtime/input_error.h"

#include <algorithm>
#include <cmath>

namespace tessera::render {
namespace {

// Piecewise-linear interpolation over points sorted by x, clamped outside.
template <typename Point, typename Get>
double interpolate(const std::vector<Point>& points, double x, Get get) {
    if (points.empty()) return 0;
    if (x <= points.front().x) return get(points.front());
    if (x >= points.back().x) return get(points.back());
    auto it = std::upper_bound(points.begin(), points.end(), x,
                               [](double value, const Point& p) { return value < p.x; });
    const Point& b = *it;
    const Point& a = *(it - 1);
    if (b.x == a.x) return get(b);
    double t = (x - a.x) / (b.x - a.x);
    return get(a) + (get(b) - get(a)) * t;
}

void check_unit(const std::string& source, const char* list, size_t i, const char* what, double v) {
    if (!(v >= 0 && v <= 1)) {
        throw InputError(fmt::format("{}: {}[{}].{} = {}; expected a value in [0, 1]", source, list,
                                     i, what, v));
    }
}

template <typename Point>
void check_order(const std::string& source, const char* list, const std::vector<Point>& points) {
    if (points.empty()) {
        throw InputError(fmt::format("{}: {} has no points; expected at least one", source, list));
    }
    for (size_t i = 0; i < points.size(); ++i) {
        if (!std::isfinite(points[i].x)) {
            throw InputError(fmt::format("{}: {}[{}] scalar = {}; expected a finite value", source,
                                         list, i, points[i].x));
        }
        if (i > 0 && points[i].x < points[i - 1].x) {
            throw InputError(fmt::format(
                "{}: {}[{}] scalar = {} is below the previous point's {}; expected non-decreasing "
                "scalar values",
                source, list, i, points[i].x, points[i - 1].x));
        }
    }
}

}  // namespace

Vec3 TransferFunction::color_at(double x) const {
    return {interpolate(color, x, [](const ColorPoint& p) { return p.r; }),
            interpolate(color, x, [](const ColorPoint& p) { return p.g; }),
            interpolate(color, x, [](const ColorPoint& p) { return p.b; })};
}

double TransferFunction::opacity_at(double x) const {
    return interpolate(opacity, x, [](const OpacityPoint& p) { return p.alpha; });
}

double TransferFunction::max_opacity(double lo, double hi) const {
    double best = std::max(opacity_at(lo), opacity_at(hi));
    for (const OpacityPoint& p : opacity) {
        if (p.x > lo && p.x < hi) best = std::max(best, p.alpha);
    }
    return best;
}

double TransferFunction::domain_lo() const {
    double lo = opacity.empty() ? 0 : opacity.front().x;
    if (!color.empty()) lo = std::min(lo, color.front().x);
    return lo;
}

double TransferFunction::domain_hi() const {
    double hi = opacity.empty() ? 0 : opacity.back().x;
    if (!color.empty()) hi = std::max(hi, color.back().x);
    return hi;
}

void validate(const TransferFunction& tf, const std::string& source) {
    check_order(source, "color", tf.color);
    check_order(source, "opacity", tf.opacity);
    for (size_t i = 0; i < tf.color.size(); ++i) {
        check_unit(source, "color", i, "r", tf.color[i].r);
        check_unit(source, "color", i, "g", tf.color[i].g);
        check_unit(source, "color", i, "b", tf.color[i].b);
    }
    for (size_t i = 0; i < tf.opacity.size(); ++i) {
        check_unit(source, "opacity", i, "alpha", tf.opacity[i].alpha);
    }
    // The table maps [domain_lo, domain_hi] onto its entries in single precision: the ends and
    // the entries per unit must be finite floats, or lookups compute NaN indices.
    const double lo = tf.domain_lo(), hi = tf.domain_hi();
    const double span = hi > lo ? hi - lo : 1.0;
    const double per_unit = (TransferLut::kLutSize - 1) / span;
    constexpr double kMaxFloat = 3.0e38;
    if (!(std::fabs(lo) < kMaxFloat && std::fabs(hi) < kMaxFloat && std::isfinite(span) &&
          per_unit < kMaxFloat)) {
        throw InputError(fmt::format(
            "{}: scalar values span [{}, {}]; expected ends within +-3e38 and a span of at least "
            "{:.3g} (the table is indexed in single precision)",
            source, lo, hi, (TransferLut::kLutSize - 1) / kMaxFloat));
    }
    if (!(tf.unit_distance > 0) || !std::isfinite(tf.unit_distance)) {
        throw InputError(fmt::format("{}: unit_distance = {}; expected a finite value > 0", source,
                                     tf.unit_distance));
    }
}

TransferLut::TransferLut(const TransferFunction& tf, double step_world) {
    double lo = tf.domain_lo(), hi = tf.domain_hi();
    if (!(hi > lo)) hi = lo + 1;  // a single point: a constant function, any spacing will do
    offset_ = static_cast<float>(lo);
    scale_ = static_cast<float>((kLutSize - 1) / (hi - lo));
    table_.resize(kLutSize);
    packed_.resize(kLutSize);
    opaque_prefix_.assign(kLutSize + 1, 0);
    const double exponent = step_world / tf.unit_distance;
    for (int i = 0; i < kLutSize; ++i) {
        double x = lo + (hi - lo) * i / (kLutSize - 1);
        double alpha = tf.opacity_at(x);
        double a = alpha >= 1.0 ? 1.0 : 1.0 - std::pow(1.0 - alpha, exponent);
        Vec3 c = tf.color_at(x);
        const double rgba[4] = {c.x * a, c.y * a, c.z * a, a};
        std::uint64_t packed = 0;
        for (int channel = 0; channel < 4; ++channel) {
            const std::uint16_t half = detail::half_from_float(static_cast<float>(rgba[channel]));
            table_[static_cast<size_t>(i)][static_cast<size_t>(channel)] =
                detail::float_from_half(half);
            packed |= std::uint64_t(half) << (16 * channel);
        }
        packed_[static_cast<size_t>(i)] = packed;
        opaque_prefix_[static_cast<size_t>(i) + 1] =
            opaque_prefix_[static_cast<size_t>(i)] + (table_[static_cast<size_t>(i)][3] > 0.f);
    }
}

bool TransferLut::is_transparent(float lo, float hi) const {
    // An empty range (every voxel NaN: min and max never set) holds no sample that shows.
    if (table_.empty() || !(lo <= hi)) return true;
    int i0 = std::max(index(lo) - 1, 0);
    int i1 = std::min(index(hi) + 1, kLutSize - 1);
    return opaque_prefix_[static_cast<size_t>(i1) + 1] == opaque_prefix_[static_cast<size_t>(i0)];
}

bool same_transfer_function(const TransferFunction& a, const TransferFunction& b) {
    if (a.unit_distance != b.unit_distance || a.color.size() != b.color.size() ||
        a.opacity.size() != b.opacity.size())
        return false;
    for (size_t i = 0; i < a.color.size(); ++i) {
        const auto &p = a.color[i], &q = b.color[i];
        if (p.x != q.x || p.r != q.r || p.g != q.g || p.b != q.b) return false;
    }
    for (size_t i = 0; i < a.opacity.size(); ++i) {
        if (a.opacity[i].x != b.opacity[i].x || a.opacity[i].alpha != b.opacity[i].alpha)
            return false;
    }
    return true;
}

}  // namespace tessera::render
