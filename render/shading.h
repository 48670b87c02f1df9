#pragma once
// Gradient shading of the volume (Blinn-Phong with one directional light, as VTK's volume
// property and ParaView's "Shade" apply it): the model a config asks for, and what a frame's
// camera makes of it for the ray kernels. docs/render.md ("Shading") gives the equations.
//
// For a sample with premultiplied colour c and opacity a (from the TransferLut), and the unit
// normal n = -grad f / |grad f| (flipped to face the viewer when it faces away, two-sided as
// VTK's default renderer lights it):
//   c' = min(a, c * (ambient + diffuse * max(n.l, 0)) + a * specular * (n.h)^specular_power)
// per channel, where l points towards the light, h = normalize(l - v) with v the view direction,
// and the specular term is taken only where n.l > 0 and n.h > 0.001 (VTK's rule). Opacity is not
// changed, so early termination and the compositing are those of the unshaded frame. Where the
// gradient is shorter than kMinGradient transfer-function table entries per voxel (flat regions,
// and NaN neighbours), the sample keeps its unshaded colour.

#include "render/math.h"

#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace tessera::render {

// The [shading] section of a config (defaults: VTK's vtkVolumeProperty). Plain data.
struct ShadingModel {
    bool enabled = false;
    double ambient = 0.1;
    double diffuse = 0.7;
    double specular = 0.2;
    double specular_power = 10.0;
    // Direction the light travels, in world space (from the light into the scene). Unset: a
    // headlight, travelling along the camera's view direction.
    std::optional<Vec3> light_direction;
};

// Throws InputError naming `source` and the key unless ambient, diffuse and specular are finite
// and in [0, 1], specular_power is finite and in [0, 1000] and light_direction is finite and
// non-zero.
void validate(const ShadingModel& model, const std::string& source);

// A gradient this short, in transfer-function table entries per voxel, counts as none.
inline constexpr float kMinGradient = 1e-3f;

// Entries of the specular table over n.h in [0, 1] (plus one), looked up by nearest entry.
inline constexpr int kSpecularTableSize = 1024;

// The shading of one frame: the model with its light and view directions fixed by the camera,
// and the table of (n.h)^specular_power. Immutable and shared by the frame's render tasks.
class Shading {
  public:
    // view_direction: the camera's forward direction (unit). Precondition: model.enabled and
    // validate(model) passed.
    Shading(const ShadingModel& model, Vec3 view_direction);

    float ambient() const { return ambient_; }
    float diffuse() const { return diffuse_; }
    float specular() const { return specular_; }
    // Unit vectors in world space: towards the light, the view direction (camera into the
    // scene) and the half vector normalize(light - view).
    Vec3 to_light() const { return to_light_; }
    Vec3 view() const { return view_; }
    Vec3 halfway() const { return halfway_; }
    // kSpecularTableSize + 1 entries: entry i is (i / kSpecularTableSize)^specular_power.
    const float* specular_table() const { return table_->data(); }

  private:
    float ambient_, diffuse_, specular_;
    Vec3 to_light_, view_, halfway_;
    std::shared_ptr<const std::vector<float>> table_;
};

// The shading of a frame seen from a camera looking along `view_direction`, or null when the
// model is disabled. Builds the specular table (about 10 us): call it once per frame. Throws
// InputError as validate(model, "shading") does.
std::shared_ptr<const Shading> make_shading(const ShadingModel& model, Vec3 view_direction);

}  // namespace tessera::render
