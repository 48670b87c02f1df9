#include "cli/time_series.h"
#include "cli/config.h"
#include "runtime/input_error.h"

#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>

using namespace tessera;
using namespace tessera::cli;

namespace {
std::string error_of_steps(const std::string& spec) {
    try {
        parse_timesteps(spec, "--timesteps");
    } catch (const InputError& e) {
        return e.what();
    }
    return "(no error)";
}
}  // namespace

TEST_CASE("the steps of --timesteps A:B[:S] are A, A+S, ... up to and including B",
          "[cli][time_series]") {
    CHECK(parse_timesteps("3:3", "--timesteps") == std::vector<int>{3});
    CHECK(parse_timesteps("0:4", "--timesteps") == std::vector<int>{0, 1, 2, 3, 4});
    CHECK(parse_timesteps("100:300:100", "--timesteps") == std::vector<int>{100, 200, 300});
    CHECK(parse_timesteps("1:10:4", "--timesteps") == std::vector<int>{1, 5, 9});
}

TEST_CASE("a bad --timesteps range is rejected naming the flag, the value and the form",
          "[cli][time_series]") {
    CHECK_THAT(error_of_steps("5:1"), Catch::Contains("--timesteps 5:1: A = 5 is after B = 1") &&
                                          Catch::Contains("expected A:B or A:B:S"));
    CHECK_THAT(error_of_steps("1:5:0"), Catch::Contains("--timesteps 1:5:0: S = 0"));
    CHECK_THAT(error_of_steps("7"), Catch::Contains("--timesteps 7: not of the form A:B[:S]"));
    CHECK_THAT(error_of_steps("1:2:3:4"), Catch::Contains("not of the form"));
    CHECK_THAT(error_of_steps("-1:4"), Catch::Contains("not non-negative integers"));
    CHECK_THAT(error_of_steps("a:4"), Catch::Contains("not non-negative integers"));
    CHECK_THAT(error_of_steps("1:99999999999"), Catch::Contains("not non-negative integers"));
    CHECK_THAT(error_of_steps("0:2000000"), Catch::Contains("2000001 steps; at most 1000000"));
}

TEST_CASE("a step field is a printf integer field, filled as printf would", "[cli][time_series]") {
    CHECK(has_step_field("t_%04d.raw"));
    CHECK(has_step_field("t_%d.raw"));
    CHECK(has_step_field("t_%4d.raw"));
    CHECK_FALSE(has_step_field("t_0004.raw"));
    CHECK_FALSE(has_step_field("t_%s.raw"));
    CHECK(with_step("t_%04d.raw", 7) == "t_0007.raw");
    CHECK(with_step("t_%d.raw", 120) == "t_120.raw");
    CHECK(with_step("t_%4d.raw", 12) == "t_  12.raw");
    CHECK(with_step("t_%02d_%02d.raw", 3) == "t_03_%02d.raw");  // only the first field
    CHECK(with_step("plain.raw", 3) == "plain.raw");
}

TEST_CASE("volume.path with a step field needs --timesteps, and --timesteps needs one",
          "[cli][time_series]") {
    const auto dir = std::filesystem::temp_directory_path() / "tessera_ts_test";
    std::filesystem::create_directories(dir);
    for (int step : {2, 4}) {
        std::ofstream(dir / ("t_000" + std::to_string(step) + "_4x4x4_uint8.raw"))
            << std::string(64, '\1');
    }
    const std::string series = (dir / "series.toml").string();
    std::ofstream(series) << "[volume]\npath = \"t_%04d_4x4x4_uint8.raw\"\n[transfer_function]\n"
                             "points = [[0, 0, 0, 0, 0], [255, 1, 1, 1, 1]]\n";
    const Config c = load_config(series, {}, 4);
    CHECK(c.volume.path == (dir / "t_0004_4x4x4_uint8.raw").string());
    CHECK(c.volume.path_pattern == (dir / "t_%04d_4x4x4_uint8.raw").string());
    CHECK(c.volume.desc.dims == render::Index3{4, 4, 4});
    CHECK_THROWS_WITH(
        load_config(series, {}),
        Catch::Contains("volume.path = \"" + (dir / "t_%04d_4x4x4_uint8.raw").string() +
                        "\" has a time-step field; render its steps with "
                        "--timesteps"));
    const std::string plain = (dir / "plain.toml").string();
    std::ofstream(plain) << "[volume]\nprocedural = { dims = [8, 8, 8] }\n[transfer_function]\n"
                            "points = [[0, 0, 0, 0, 0], [255, 1, 1, 1, 1]]\n";
    CHECK_THROWS_WITH(load_config(plain, {}, 0),
                      Catch::Contains("volume.procedural has no time steps"));
    CHECK_THROWS_WITH(
        load_config(plain, {"volume.path=\"" + (dir / "t_0002_4x4x4_uint8.raw").string() + "\""},
                    0),
        Catch::Contains("has no time-step field; --timesteps needs one"));
}
