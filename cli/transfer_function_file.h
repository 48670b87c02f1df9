#pragma once
// Reads a transfer function from JSON: a ParaView colour-map preset (an object, or an array whose
// first object is used, with "RGBPoints" = [x, r, g, b, ...] and "Points" = [x, alpha, mid,
// sharpness, ...]; midpoint/sharpness other than 0.5/0 are rejected, not approximated), or
// Tessera's own {"points": [[x, r, g, b, alpha], ...]} (other keys are descriptive and ignored;
// the opacity unit distance is set in the config's transfer_function.unit_distance). A preset
// whose "ColorSpace" is not "RGB" is rejected: only RGB interpolation is implemented.

#include "render/transfer_function.h"

#include <string>

namespace tessera::cli {

// Throws InputError naming the file for a missing file, malformed JSON, or bad points.
render::TransferFunction read_transfer_function_file(const std::string& path);

}  // namespace tessera::cli
