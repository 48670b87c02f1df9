#include "render/shading.h"

#include "runtime/input_error.h"

#include <cmath>

namespace tessera::render {

void validate(const ShadingModel& model, const std::string& source) {
    const std::pair<const char*, double> coefficients[] = {
        {"ambient", model.ambient}, {"diffuse", model.diffuse}, {"specular", model.specular}};
    for (const auto& [key, value] : coefficients) {
        if (!(value >= 0 && value <= 1)) {
            throw InputError(
                fmt::format("{}.{} = {}; expected a value in [0, 1]", source, key, value));
        }
    }
    if (!(model.specular_power >= 0 && model.specular_power <= 1000)) {
        throw InputError(fmt::format("{}.specular_power = {}; expected a value in [0, 1000]",
                                     source, model.specular_power));
    }
    if (const auto& d = model.light_direction) {
        const double len = length(*d);
        if (!std::isfinite(len) || len == 0) {
            throw InputError(fmt::format(
                "{}.light_direction = {}; expected a finite, non-zero direction (the way the "
                "light travels, world space)",
                source, *d));
        }
    }
}

Shading::Shading(const ShadingModel& model, Vec3 view_direction)
    : ambient_(static_cast<float>(model.ambient)),
      diffuse_(static_cast<float>(model.diffuse)),
      specular_(static_cast<float>(model.specular)) {
    view_ = normalize(view_direction);
    to_light_ = model.light_direction ? normalize(*model.light_direction) * -1.0 : view_ * -1.0;
    const Vec3 h = to_light_ - view_;
    // A light straight behind the volume (l = v) has no half vector; n.h is then 0 everywhere
    // (VTK leaves the zero vector as it is, too).
    halfway_ = length(h) > 0 ? normalize(h) : Vec3{};
    auto table = std::make_shared<std::vector<float>>(kSpecularTableSize + 1);
    for (int i = 0; i <= kSpecularTableSize; ++i) {
        (*table)[size_t(i)] =
            static_cast<float>(std::pow(double(i) / kSpecularTableSize, model.specular_power));
    }
    table_ = std::move(table);
}

std::shared_ptr<const Shading> make_shading(const ShadingModel& model, Vec3 view_direction) {
    if (!model.enabled) return nullptr;
    validate(model, "shading");  // the in-situ API's settings reach here unchecked
    return std::make_shared<const Shading>(model, view_direction);
}

}  // namespace tessera::render
