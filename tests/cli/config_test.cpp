#include "cli/config.h"
#include "runtime/input_error.h"

#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>

using namespace tessera;
using namespace tessera::cli;

namespace {
// Writes `text` to a temporary config file and returns its path.
std::string write_config(const std::string& name, const std::string& text) {
    auto path = std::filesystem::temp_directory_path() / ("tessera_cfg_" + name + ".toml");
    std::ofstream(path) << text;
    return path.string();
}

const char* kMinimal = R"([volume]
procedural = { dims = [32, 32, 32] }
[transfer_function]
points = [[0, 0, 0, 0, 0], [255, 1, 1, 1, 1]]
)";

std::string error_of(const std::string& path, const std::vector<std::string>& sets = {}) {
    try {
        load_config(path, sets);
    } catch (const InputError& e) {
        return e.what();
    }
    return "(no error)";
}
}  // namespace

TEST_CASE("a minimal config takes the documented defaults", "[cli][config]") {
    Config c = load_config(write_config("minimal", kMinimal), {});
    CHECK(c.width == 1920);
    CHECK(c.height == 1080);
    CHECK(c.block_size == render::Index3{64, 64, 64});
    CHECK(c.tile_width == 128);
    CHECK(c.step_voxels == 0.5);
    CHECK(c.threads == 0);
    CHECK(c.volume.procedural);
    CHECK(c.volume.desc.dims == render::Index3{32, 32, 32});
    CHECK(c.camera.fov_deg == 30);
    CHECK(c.camera.look_at.x == Approx(15.5));
}

TEST_CASE("a --set override replaces any key and gets the same validation", "[cli][config]") {
    std::string path = write_config("set", kMinimal);
    Config c = load_config(path, {"decomposition.block_size=[16,32,8]", "image.width=800",
                                  "camera.orbit.frames=12", "render.step=0.25"});
    CHECK(c.block_size == render::Index3{16, 32, 8});
    CHECK(c.width == 800);
    REQUIRE(c.orbit);
    CHECK(c.orbit->frames == 12);
    CHECK(c.step_voxels == 0.25);
    CHECK_THAT(error_of(path, {"camera.fov_deg=200"}),
               Catch::Contains("--set camera.fov_deg=200") && Catch::Contains("= 200") &&
                   Catch::Contains("(0, 180)"));
    CHECK_THAT(error_of(path, {"image.widht=3"}), Catch::Contains("unknown key image.widht"));
    CHECK_THAT(error_of(path, {"nodot"}), Catch::Contains("section.key=value"));
    CHECK_THAT(error_of(path, {"image.width=[1,"}), Catch::Contains("not valid TOML"));
}

TEST_CASE("an unknown key in [camera] is rejected with its line number", "[cli][config]") {
    std::string path =
        write_config("unknown", std::string(kMinimal) + "[camera]\nfov_deg = 30\nzoom = 2\n");
    CHECK_THAT(error_of(path),
               Catch::Contains(path + ":7:1") && Catch::Contains("unknown key camera.zoom"));
}

TEST_CASE("a value of the wrong type is rejected naming the key, value and expected type",
          "[cli][config]") {
    std::string path = write_config("type", std::string(kMinimal) + "[image]\nwidth = 1.5\n");
    CHECK_THAT(error_of(path), Catch::Contains(":6:9") && Catch::Contains("image.width = 1.5") &&
                                   Catch::Contains("expected an integer"));
    path = write_config("type2", std::string(kMinimal) + "[decomposition]\nblock_size = 64\n");
    CHECK_THAT(error_of(path), Catch::Contains("decomposition.block_size = 64") &&
                                   Catch::Contains("array of 3 numbers"));
}

TEST_CASE("bad sizes and ranges are rejected, never clamped", "[cli][config]") {
    std::string path = write_config("ranges", kMinimal);
    CHECK_THAT(error_of(path, {"decomposition.block_size=[0,8,8]"}),
               Catch::Contains("block_size = [0, 8, 8]") && Catch::Contains("positive integers"));
    CHECK_THAT(error_of(path, {"decomposition.tile_size=[-4,8]"}),
               Catch::Contains("tile_size = [-4, 8]"));
    CHECK_THAT(error_of(path, {"image.height=0"}), Catch::Contains("image.height = 0"));
    CHECK_THAT(error_of(path, {"camera.fov_deg=0"}), Catch::Contains("camera.fov_deg = 0"));
    CHECK_THAT(error_of(path, {"render.step=0"}), Catch::Contains("render.step = 0"));
    CHECK_THAT(error_of(path, {"runtime.threads=-1"}), Catch::Contains("runtime.threads = -1"));
    CHECK_THAT(error_of(path, {"render.termination_alpha=1.5"}),
               Catch::Contains("termination_alpha = 1.5"));
    CHECK_THAT(error_of(path, {"decomposition.distribution=\"random\""}),
               Catch::Contains("\"random\"") && Catch::Contains("round-robin"));
    CHECK_THAT(error_of(path, {"transfer_function.points=[[0, 0, 0, 0, 1.4]]"}),
               Catch::Contains("opacity[0].alpha = 1.4"));
}

TEST_CASE("a volume needs exactly one of path or procedural, and a raw name gives dims",
          "[cli][config]") {
    std::string both = write_config("both", R"([volume]
path = "x_4x4x4_uint8.raw"
procedural = { dims = [4, 4, 4] }
[transfer_function]
points = [[0, 0, 0, 0, 0]]
)");
    CHECK_THAT(error_of(both), Catch::Contains("exactly one of path or procedural"));
    std::string raw = write_config("raw", R"([volume]
path = "brain_301x370x316_uint8.raw"
spacing = [0.5, 0.5, 0.5]
[transfer_function]
points = [[0, 0, 0, 0, 0]]
)");
    Config c = load_config(raw, {});
    CHECK(c.volume.desc.dims == render::Index3{301, 370, 316});
    CHECK(c.volume.desc.spacing.x == 0.5);
    CHECK(std::filesystem::path(c.volume.path).parent_path() ==
          std::filesystem::temp_directory_path());
    std::string noname = write_config("noname", R"([volume]
path = "brain.raw"
[transfer_function]
points = [[0, 0, 0, 0, 0]]
)");
    CHECK_THAT(error_of(noname), Catch::Contains("volume.dims and volume.type"));
}

TEST_CASE("the shipped configs parse", "[cli][config]") {
    for (const char* name : {"default.toml", "brain.toml"}) {
        CAPTURE(name);
        Config c = load_config(std::string(TESSERA_SOURCE_DIR) + "/configs/" + name, {});
        CHECK(c.width == 1920);
        CHECK_FALSE(c.transfer_function.opacity.empty());
    }
}

TEST_CASE("offline keys: volume.mode, runtime.max_block_memory with units, runtime.io_threads",
          "[cli][config]") {
    std::string path = write_config("offline", kMinimal);
    Config c = load_config(path, {"volume.mode=\"offline\"", "runtime.max_block_memory=\"256 MiB\"",
                                  "runtime.io_threads=3"});
    CHECK(c.volume.offline);
    CHECK(c.max_block_memory == 256LL << 20);
    CHECK(c.io_threads == 3);
    CHECK(load_config(path, {"volume.mode=\"offline\"", "runtime.max_block_memory=1000"})
              .max_block_memory == 1000);
    CHECK(load_config(path, {"volume.mode=\"offline\"", "runtime.max_block_memory=\"1.5 GiB\""})
              .max_block_memory == (3LL << 29));
    CHECK_FALSE(load_config(path, {}).volume.offline);
    CHECK(load_config(path, {}).io_threads == 2);
    CHECK_THAT(error_of(path, {"volume.mode=\"lazy\""}),
               Catch::Contains("volume.mode = \"lazy\"; expected \"in-situ\"") &&
                   Catch::Contains("\"offline\""));
    CHECK_THAT(error_of(path, {"volume.mode=\"offline\"", "runtime.max_block_memory=\"256 MB\""}),
               Catch::Contains("runtime.max_block_memory = \"256 MB\"; expected bytes") &&
                   Catch::Contains("MiB"));
    CHECK_THAT(error_of(path, {"volume.mode=\"offline\"", "runtime.max_block_memory=-5"}),
               Catch::Contains("runtime.max_block_memory = -5; expected bytes >= 0"));
    CHECK_THAT(error_of(path, {"runtime.max_block_memory=\"1 GiB\""}),
               Catch::Contains("--set runtime.max_block_memory=\"1 GiB\"") &&
                   Catch::Contains("bounds the blocks of volume.mode = \"offline\""));
    CHECK_THAT(error_of(path, {"volume.mode=\"offline\"", "runtime.max_block_memory=1000000",
                               "runtime.io_threads=0"}),
               Catch::Contains("needs runtime.io_threads >= 1"));
    CHECK_THAT(error_of(path, {"runtime.io_threads=65"}),
               Catch::Contains("runtime.io_threads = 65; expected an integer in [0, 64]"));
}

TEST_CASE("volume.format comes from the name or the key, and headers are the only source of dims",
          "[cli][config]") {
    const char* rest = R"(
[transfer_function]
points = [[0, 0, 0, 0, 0], [255, 1, 1, 1, 1]]
)";
    std::string unknown =
        write_config("format_unknown", std::string("[volume]\npath = \"volume.dat\"\n") + rest);
    CHECK_THAT(error_of(unknown), Catch::Contains("volume.path = ") &&
                                      Catch::Contains("volume.dat") &&
                                      Catch::Contains("the format is not clear from the name") &&
                                      Catch::Contains("set volume.format"));
    CHECK_THAT(error_of(unknown, {"volume.format=\"tiff\""}),
               Catch::Contains("volume.format = \"tiff\"; expected \"raw\", \"nrrd\", \"nifti\", "
                               "\"hdf5\" or \"bricked\""));
    // A header format with dims in the config: refused, the header says them.
    std::string nrrd = write_config(
        "format_nrrd", std::string("[volume]\npath = \"x.nrrd\"\ndims = [4, 4, 4]\n") + rest);
    CHECK_THAT(error_of(nrrd),
               Catch::Contains("volume.dims is read from the nrrd file's header; remove it"));
    std::string h5 = write_config("format_h5", std::string("[volume]\npath = \"x.h5\"\n") + rest);
    CHECK_THAT(error_of(h5), Catch::Contains("is an HDF5 file: set volume.dataset"));
    std::string raw = write_config(
        "format_raw",
        std::string("[volume]\npath = \"v_4x4x4_uint8.raw\"\ndataset = \"/v\"\n") + rest);
    CHECK_THAT(error_of(raw),
               Catch::Contains("volume.dataset = \"/v\" applies to HDF5 files only"));
    CHECK_THAT(error_of(write_config("format_proc", kMinimal), {"volume.format=\"raw\""}),
               Catch::Contains("volume.format applies to volume files only"));
    CHECK(load_config(write_config("format_raw_ok",
                                   std::string("[volume]\npath = \"v_4x4x4_uint8.raw\"\n") + rest),
                      {})
              .volume.format == VolumeFormat::Raw);
}

TEST_CASE("an orbit whose camera would look along up is refused, naming the frame",
          "[cli][config]") {
    // The eye on the x axis of the look-at point; an orbit about x at elevation 0 moves it onto
    // the z axis, where it looks along up = z.
    std::string path = write_config("orbit_up", std::string(kMinimal) + R"([camera]
position = [115.5, 15.5, 15.5]
look_at = [15.5, 15.5, 15.5]
up = [0, 0, 1]
orbit = { frames = 8, axis = [1, 0, 0], elevation_deg = 0.0 }
)");
    const std::string error = error_of(path);
    CHECK_THAT(error, Catch::Contains("camera.orbit") && Catch::Contains("frame 0 of 8") &&
                          Catch::Contains("parallel to the view direction"));
    // Without the elevation the orbit turns up with the eye: every frame is valid.
    std::string fine = write_config("orbit_fine", std::string(kMinimal) + R"([camera]
position = [115.5, 15.5, 15.5]
look_at = [15.5, 15.5, 15.5]
up = [0, 0, 1]
orbit = { frames = 8, axis = [1, 0, 0] }
)");
    CHECK(error_of(fine) == "(no error)");
}

TEST_CASE(
    "[shading] takes VTK's defaults, a headlight unless light_direction is given, and "
    "rejects bad values naming the key",
    "[cli][config]") {
    std::string path = write_config("shading", kMinimal);
    Config c = load_config(path, {});
    CHECK_FALSE(c.shading.enabled);
    CHECK(c.shading.ambient == 0.1);
    CHECK(c.shading.diffuse == 0.7);
    CHECK(c.shading.specular == 0.2);
    CHECK(c.shading.specular_power == 10.0);
    CHECK_FALSE(c.shading.light_direction);
    c = load_config(path, {"shading.enabled=true", "shading.light_direction=[0, 1, -2]",
                           "shading.specular_power=40", "shading.ambient=0.3"});
    CHECK(c.shading.enabled);
    REQUIRE(c.shading.light_direction);
    CHECK(c.shading.light_direction->z == -2.0);
    CHECK(c.shading.specular_power == 40.0);
    CHECK(frame_settings(c).shading.ambient == 0.3);
    CHECK_THAT(error_of(path, {"shading.diffuse=1.5"}),
               Catch::Contains("shading.diffuse = 1.5; expected a value in [0, 1]"));
    CHECK_THAT(error_of(path, {"shading.ambient=-0.1"}), Catch::Contains("shading.ambient = -0.1"));
    CHECK_THAT(error_of(path, {"shading.specular_power=2000"}),
               Catch::Contains("shading.specular_power = 2000; expected a value in [0, 1000]"));
    CHECK_THAT(error_of(path, {"shading.light_direction=[0, 0, 0]"}),
               Catch::Contains("shading.light_direction = (0, 0, 0); expected a finite, non-zero"));
    CHECK_THAT(error_of(path, {"shading.light_direction=[1, 2]"}),
               Catch::Contains("shading.light_direction"));
    CHECK_THAT(error_of(path, {"shading.enabled=1"}), Catch::Contains("shading.enabled = 1"));
    CHECK_THAT(error_of(path, {"shading.gloss=1"}), Catch::Contains("unknown key shading.gloss"));
}
