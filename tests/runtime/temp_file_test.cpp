#include "runtime/temp_file.h"

#include <catch2/catch.hpp>

#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <system_error>

using tessera::runtime::TempFile;

namespace {
std::filesystem::path scratch(const std::string& name) {
    auto dir = std::filesystem::temp_directory_path() / ("tessera_temp_file_" + name);
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
    return dir;
}
}  // namespace

TEST_CASE("temporary names are unpredictable, keep the extension, and never collide",
          "[runtime][temp_file]") {
    const auto dir = scratch("names");
    const std::string final_path = (dir / "frame.png").string();
    TempFile a(final_path, ".png"), b(final_path, ".png");
    CHECK(a.path() != b.path());
    const std::regex form(".*/frame\\.tmp\\." + std::to_string(::getpid()) +
                          "\\.[0-9a-f]{16}\\.png");
    CHECK(std::regex_match(a.path(), form));
    CHECK(std::filesystem::exists(a.path()));
    CHECK(a.fd() >= 0);
}

TEST_CASE("an uncommitted temporary file is removed; a committed one replaces the final file",
          "[runtime][temp_file]") {
    const auto dir = scratch("commit");
    const std::string final_path = (dir / "stats.json").string();
    std::string left;
    {
        TempFile t(final_path);
        left = t.path();
    }
    CHECK_FALSE(std::filesystem::exists(left));
    std::ofstream(final_path) << "old";
    {
        TempFile t(final_path);
        REQUIRE(::write(t.fd(), "new", 3) == 3);
        t.commit();
        left = t.path();
    }
    CHECK_FALSE(std::filesystem::exists(left));
    std::ifstream in(final_path);
    std::string text;
    in >> text;
    CHECK(text == "new");
}

TEST_CASE("a temporary file takes the umask, and a missing directory is an error naming it",
          "[runtime][temp_file]") {
    const auto dir = scratch("mode");
    const mode_t old = ::umask(027);
    {
        TempFile t((dir / "out.raw").string());
        struct stat info {};
        REQUIRE(::stat(t.path().c_str(), &info) == 0);
        CHECK((info.st_mode & 0777) == 0640);
    }
    ::umask(old);
    CHECK_THROWS_MATCHES(TempFile((dir / "missing" / "out.raw").string()), std::system_error,
                         Catch::Predicate<std::system_error>([](const std::system_error& e) {
                             return std::string(e.what()).find("missing/out.raw") !=
                                    std::string::npos;
                         }));
}
