#include "cli/transfer_function_file.h"
#include "runtime/input_error.h"

#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>

using namespace tessera;
using namespace tessera::cli;

namespace {
std::string write_json(const std::string& name, const std::string& text) {
    auto path = std::filesystem::temp_directory_path() / ("tessera_tf_" + name + ".json");
    std::ofstream(path) << text;
    return path.string();
}
}  // namespace

TEST_CASE("a ParaView colour-map preset is read with its RGB and opacity points",
          "[cli][transfer_function_file]") {
    auto tf = read_transfer_function_file(write_json("pv", R"([{"Name": "x",
        "RGBPoints": [0, 0, 0, 1, 100, 1, 0.5, 0],
        "Points": [0, 0, 0.5, 0, 50, 0.2, 0.5, 0, 100, 0.8, 0.5, 0]}])"));
    REQUIRE(tf.color.size() == 2);
    REQUIRE(tf.opacity.size() == 3);
    CHECK(tf.opacity_at(75) == Approx(0.5));
    CHECK(tf.color_at(50).y == Approx(0.25));
}

TEST_CASE("the shipped brain transfer function matches the comparison scene's",
          "[cli][transfer_function_file]") {
    auto tf =
        read_transfer_function_file(std::string(TESSERA_SOURCE_DIR) + "/configs/tf_brain.json");
    CHECK(tf.opacity_at(118) == Approx(0.12));
    CHECK(tf.opacity_at(40) == 0);
    CHECK(tf.color_at(108).z == Approx(0.65));
}

TEST_CASE("bad transfer function files are rejected naming the file",
          "[cli][transfer_function_file]") {
    std::string bad = write_json("bad", "{ not json");
    CHECK_THROWS_WITH(read_transfer_function_file(bad),
                      Catch::Contains(bad) && Catch::Contains("not valid JSON"));
    // A number past a double: nlohmann's out_of_range escaped as exit 1 (found by fuzzing).
    std::string huge = write_json("huge", R"({"points": [[-1e400, 0, 0, 0, 0], [1, 1, 1, 1, 1]]})");
    CHECK_THROWS_WITH(read_transfer_function_file(huge), Catch::Contains(huge) &&
                                                             Catch::Contains("not valid JSON") &&
                                                             Catch::Contains("number overflow"));
    std::string sharp =
        write_json("sharp", R"({"RGBPoints": [0, 0, 0, 0], "Points": [0, 0, 0.3, 0]})");
    CHECK_THROWS_WITH(read_transfer_function_file(sharp), Catch::Contains("midpoint 0.3"));
    std::string none = write_json("none", R"({"Name": "x"})");
    CHECK_THROWS_AS(read_transfer_function_file(none), InputError);
    CHECK_THROWS_WITH(read_transfer_function_file("/nonexistent.json"),
                      Catch::Contains("/nonexistent.json"));
}
