#include "cli/convert_command.h"

#include "cli/config.h"
#include "cli/volume_file.h"
#include "render/bricked_volume.h"
#include "render/procedural_volume.h"
#include "render/raw_volume.h"
#include "runtime/input_error.h"
#include "runtime/log.h"
#include "runtime/scheduler.h"

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <memory>

namespace tessera::cli {
namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
    return s.size() >= suffix.size() &&
           s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

render::Index3 three(const std::vector<std::int64_t>& v, const char* flag) {
    if (v.size() == 1) return {v[0], v[0], v[0]};
    if (v.size() == 3) return {v[0], v[1], v[2]};
    throw InputError(fmt::format("{} has {} values; expected 1 or 3 (N or X,Y,Z)", flag, v.size()));
}

struct Input {
    std::shared_ptr<render::VolumeSource> source;
    render::Index3 block_size{64, 64, 64};
    bool spacing_default = false;  // raw input without --spacing: 1, 1, 1
};

Input open_input(const ConvertOptions& o) {
    Input in;
    if (ends_with(o.input, ".toml")) {
        if (!o.dims.empty() || !o.type.empty() || !o.format.empty() || !o.dataset.empty() ||
            !o.spacing.empty()) {
            throw InputError(fmt::format(
                "{}: a TOML input says its volume in [volume]; --dims, --type, --spacing, "
                "--format and --dataset apply to volume files only",
                o.input));
        }
        Config c = load_config(o.input, o.sets);
        in.block_size = c.block_size;
        if (c.volume.procedural) {
            in.source = std::make_shared<render::ProceduralVolume>(c.volume.desc);
        } else if (c.volume.file) {
            in.source = c.volume.file;
        } else {
            in.source = std::make_shared<render::RawVolume>(
                c.volume.path, c.volume.desc, c.volume.header_bytes, c.volume.big_endian);
        }
        return in;
    }
    if (!o.sets.empty()) throw InputError("--set applies to a TOML input only");
    if (!std::filesystem::exists(o.input))
        throw InputError(fmt::format("{}: input volume not found", o.input));
    std::optional<VolumeFormat> format;
    if (!o.format.empty()) {
        format = parse_volume_format(o.format);
        if (!format) {
            throw InputError(
                fmt::format("--format {}: expected raw, nrrd, nifti, hdf5 or bricked", o.format));
        }
    } else {
        format = format_from_path(o.input);
        if (!format) {
            throw InputError(
                fmt::format("{}: the format is not clear from the name (.raw, .nrrd, .nhdr, .nii, "
                            ".nii.gz, .h5, .hdf5, .tsb); pass --format",
                            o.input));
        }
    }
    if (*format != VolumeFormat::Raw &&
        (!o.dims.empty() || !o.type.empty() || !o.spacing.empty())) {
        throw InputError(fmt::format(
            "{}: --dims, --type and --spacing apply to raw input only; a {} file has a header",
            o.input, to_string(*format)));
    }
    if (*format == VolumeFormat::Hdf5 && o.dataset.empty()) {
        throw InputError(fmt::format(
            "{}: HDF5 input needs --dataset (the 3D dataset's path, e.g. /volume)", o.input));
    }
    if (*format != VolumeFormat::Hdf5 && !o.dataset.empty()) {
        throw InputError(fmt::format("--dataset {} applies to HDF5 input only", o.dataset));
    }
    if (*format != VolumeFormat::Raw) {
        in.source = open_volume_file(*format, o.input, o.dataset);
        return in;
    }
    render::VolumeDesc desc;
    if (auto name = render::parse_raw_name(o.input)) {
        desc.dims = name->dims;
        desc.type = name->type;
    }
    if (!o.dims.empty()) {
        if (o.dims.size() != 3)
            throw InputError(fmt::format("--dims has {} values; expected X,Y,Z", o.dims.size()));
        desc.dims = {o.dims[0], o.dims[1], o.dims[2]};
    }
    if (!o.type.empty()) {
        auto t = render::parse_scalar_type(o.type);
        if (!t)
            throw InputError(fmt::format("--type {}: expected uint8, uint16 or float32", o.type));
        desc.type = *t;
    }
    if (desc.dims[0] == 0) {
        throw InputError(
            fmt::format("{}: the name does not say dims and type (name_XxYxZ_type.raw); pass "
                        "--dims X,Y,Z and --type",
                        o.input));
    }
    if (!o.spacing.empty()) {
        if (o.spacing.size() != 3) {
            throw InputError(
                fmt::format("--spacing has {} values; expected X,Y,Z", o.spacing.size()));
        }
        for (int a = 0; a < 3; ++a) {
            if (!(o.spacing[size_t(a)] > 0 && std::isfinite(o.spacing[size_t(a)]))) {
                throw InputError(fmt::format("--spacing {},{},{}: expected finite values > 0",
                                             o.spacing[0], o.spacing[1], o.spacing[2]));
            }
        }
        desc.spacing = {o.spacing[0], o.spacing[1], o.spacing[2]};
    }
    in.spacing_default = o.spacing.empty();
    in.source = std::make_shared<render::RawVolume>(o.input, desc);
    return in;
}

}  // namespace

void run_convert(const ConvertOptions& o, int num_ranks) {
    auto log = logger("cli");
    if (num_ranks != 1) {
        throw InputError(fmt::format(
            "tessera convert runs on one rank; it was started on {} (drop mpirun)", num_ranks));
    }
    const bool raw = ends_with(o.output, ".raw");
    if (!ends_with(o.output, ".tsb") && !raw) {
        throw InputError(fmt::format(
            "{}: tessera convert writes a bricked volume (*.tsb) or a raw copy (*.raw); "
            "name the output so",
            o.output));
    }
    const std::filesystem::path dir = std::filesystem::path(o.output).parent_path();
    if (!dir.empty() && !std::filesystem::is_directory(dir)) {
        throw InputError(fmt::format("{}: directory {} does not exist", o.output, dir.string()));
    }
    Input in = open_input(o);
    if (!o.block_size.empty()) {
        in.block_size = three(o.block_size, "--block-size");
        for (int a = 0; a < 3; ++a) {
            if (in.block_size[a] < 1) {
                throw InputError(
                    fmt::format("--block-size {}x{}x{}: expected at least 1 cell per axis",
                                in.block_size[0], in.block_size[1], in.block_size[2]));
            }
        }
    }
    const auto start = std::chrono::steady_clock::now();
    std::unique_ptr<render::BrickedWriter> bricked;
    std::unique_ptr<render::RawWriter> raw_writer;
    if (raw) {
        raw_writer = std::make_unique<render::RawWriter>(o.output, in.source->desc());
    } else {
        bricked =
            std::make_unique<render::BrickedWriter>(o.output, in.source->desc(), in.block_size);
    }
    const render::BlockLayout layout(in.source->desc(), in.block_size, "--block-size");
    runtime::Scheduler scheduler({o.threads, false});
    runtime::TaskGroup group;
    std::atomic<std::int64_t> bytes{0};
    for (const render::BlockExtent& e : layout.extents()) {
        scheduler.spawn(group, {runtime::TaskKind::Load, -1, -1, e.id}, [&, e] {
            render::BlockData block = in.source->load_block(e);
            if (raw_writer) {
                raw_writer->write_block(block);
            } else {
                bricked->write_block(block);
            }
            bytes += static_cast<std::int64_t>(block.storage->size());
        });
    }
    group.wait();
    if (raw_writer) {
        raw_writer->commit();
    } else {
        bricked->commit();
    }
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const render::VolumeDesc& d = in.source->desc();
    log->info(
        "wrote {}: {}x{}x{} {}, spacing {} x {} x {}{}, as {} blocks of {}x{}x{} ({} MiB with "
        "ghosts) in {:.2f} s",
        o.output, d.dims[0], d.dims[1], d.dims[2], render::to_string(d.type), d.spacing.x,
        d.spacing.y, d.spacing.z,
        in.spacing_default ? " (a raw file has none: the default; pass --spacing X,Y,Z)" : "",
        layout.num_blocks(), in.block_size[0], in.block_size[1], in.block_size[2],
        bytes.load() >> 20, seconds);
}

}  // namespace tessera::cli
