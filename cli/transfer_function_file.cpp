#include "cli/transfer_function_file.h"

#include "runtime/input_error.h"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>

namespace tessera::cli {
namespace {

std::vector<double> flat_numbers(const nlohmann::json& array, const std::string& path,
                                 const char* key, size_t stride) {
    if (!array.is_array() || array.empty() || array.size() % stride != 0) {
        throw InputError(fmt::format(
            "{}: \"{}\" must be a non-empty array of numbers, {} per point", path, key, stride));
    }
    std::vector<double> out;
    for (size_t i = 0; i < array.size(); ++i) {
        if (!array[i].is_number()) {
            throw InputError(fmt::format("{}: \"{}\"[{}] = {}; expected a number", path, key, i,
                                         array[i].dump()));
        }
        out.push_back(array[i].get<double>());
    }
    return out;
}

}  // namespace

render::TransferFunction read_transfer_function_file(const std::string& path) {
    if (std::filesystem::is_directory(path)) {
        throw InputError(
            fmt::format("{}: is a directory; expected a transfer function JSON file", path));
    }
    // A FIFO (or device) would block the read forever.
    if (std::filesystem::exists(path) && !std::filesystem::is_regular_file(path)) {
        throw InputError(fmt::format(
            "{}: is not a regular file (a FIFO, device or socket); expected a transfer function "
            "JSON file",
            path));
    }
    std::ifstream in(path);
    if (!in) throw InputError(fmt::format("{}: cannot open transfer function file", path));
    nlohmann::json doc;
    try {
        doc = nlohmann::json::parse(in);
    } catch (const nlohmann::json::exception& e) {
        // parse_error, and out_of_range for a number past a double (1e400): found by fuzzing.
        throw InputError(fmt::format("{}: not valid JSON: {}", path, e.what()));
    }
    if (doc.is_array()) {
        if (doc.empty() || !doc[0].is_object()) {
            throw InputError(
                fmt::format("{}: expected a ParaView preset (an array of objects)", path));
        }
        doc = doc[0];
    }
    if (!doc.is_object()) throw InputError(fmt::format("{}: expected a JSON object", path));
    render::TransferFunction tf;
    if (doc.contains("ColorSpace") && doc["ColorSpace"] != "RGB") {
        throw InputError(fmt::format("{}: ColorSpace = {}; only \"RGB\" interpolation is supported",
                                     path, doc["ColorSpace"].dump()));
    }
    if (doc.contains("RGBPoints")) {
        std::vector<double> rgb = flat_numbers(doc["RGBPoints"], path, "RGBPoints", 4);
        for (size_t i = 0; i < rgb.size(); i += 4)
            tf.color.push_back({rgb[i], rgb[i + 1], rgb[i + 2], rgb[i + 3]});
        if (!doc.contains("Points")) {
            throw InputError(fmt::format(
                "{}: has RGBPoints but no \"Points\" (opacity); both are needed", path));
        }
        std::vector<double> op = flat_numbers(doc["Points"], path, "Points", 4);
        for (size_t i = 0; i < op.size(); i += 4) {
            if (op[i + 2] != 0.5 || op[i + 3] != 0.0) {
                throw InputError(fmt::format(
                    "{}: Points[{}] has midpoint {} and sharpness {}; only 0.5 and 0 (linear) are "
                    "supported",
                    path, i / 4, op[i + 2], op[i + 3]));
            }
            tf.opacity.push_back({op[i], op[i + 1]});
        }
    } else if (doc.contains("points")) {
        const nlohmann::json& pts = doc["points"];
        if (!pts.is_array() || pts.empty()) {
            throw InputError(fmt::format(
                "{}: \"points\" must be a non-empty array of [x, r, g, b, alpha]", path));
        }
        for (size_t i = 0; i < pts.size(); ++i) {
            std::vector<double> q = flat_numbers(pts[i], path, "points", 5);
            if (q.size() != 5) {
                throw InputError(
                    fmt::format("{}: points[{}] has {} numbers; expected 5 (x, r, g, b, alpha)",
                                path, i, q.size()));
            }
            tf.color.push_back({q[0], q[1], q[2], q[3]});
            tf.opacity.push_back({q[0], q[4]});
        }
    } else {
        throw InputError(fmt::format(
            "{}: neither \"RGBPoints\"+\"Points\" (ParaView preset) nor \"points\" found", path));
    }
    render::validate(tf, path);
    return tf;
}

}  // namespace tessera::cli
