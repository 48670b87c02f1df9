// gray_scott: an MPI mini-app that renders itself through Tessera's in-situ API
// (composite/in_situ.h). A 3D Gray-Scott reaction-diffusion system on an N^3 grid, decomposed
// into z-slabs over the ranks; every --every steps the V concentration is rendered, without
// writing data to disk, and rank 0 writes frame_%04d.png. See cli/gray_scott/README.md.
//
// Each rank's slab is stored with one ghost plane below and two above: exactly the voxels
// Tessera's blocks need (their cells, the +1 face and one ghost layer), so the blocks are handed
// over in place (zero-copy). The update of a voxel reads the same neighbours in the same order
// whatever the decomposition, so the field, and therefore the picture, does not depend on the
// rank count (up to the block decomposition's one 8-bit level).

#include "composite/in_situ.h"
#include "runtime/input_error.h"

#include <OpenImageIO/imageio.h>
#include <mpi.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

namespace {

using tessera::composite::FrameResult;
using tessera::composite::FrameSettings;
using tessera::composite::InSituRenderer;
using tessera::render::Index3;

struct Options {
    int n = 96;  // grid points per axis
    int steps = 2000;
    int every = 250;  // render every this many steps (0: never)
    int blocks_per_rank = 1;  // Tessera blocks per rank's slab
    int width = 640, height = 480;
    std::string out = "gray_scott";  // directory for frame_%04d.png
    int dump_step = -1;  // write the field as raw + a tessera config at this step, and an EXR
    bool measure_idle = false;
    int rounds = 10;  // --measure-idle: rounds without and with an idle renderer
    bool async = false;
};

[[noreturn]] void usage(const char* what) {
    std::fprintf(
        stderr,
        "gray_scott: %s\nusage: gray_scott [--n N] [--steps S] [--every E] [--blocks-per-rank B] "
        "[--size WxH] [--out DIR] [--dump-step S] [--async] [--measure-idle [--rounds R]]\n",
        what);
    std::exit(2);
}

Options parse(int argc, char** argv) {
    Options o;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        auto value = [&]() -> std::string {
            if (i + 1 >= argc) usage(("missing value after " + a).c_str());
            return argv[++i];
        };
        auto number = [&](int lo) {
            const std::string v = value();
            char* end = nullptr;
            const long x = std::strtol(v.c_str(), &end, 10);
            if (*end || x < lo || x > 1 << 20)
                usage((a + " " + v + ": expected an integer >= " + std::to_string(lo)).c_str());
            return static_cast<int>(x);
        };
        if (a == "--n")
            o.n = number(8);
        else if (a == "--steps")
            o.steps = number(0);
        else if (a == "--every")
            o.every = number(0);
        else if (a == "--blocks-per-rank")
            o.blocks_per_rank = number(1);
        else if (a == "--out")
            o.out = value();
        else if (a == "--dump-step")
            o.dump_step = number(0);
        else if (a == "--async")
            o.async = true;
        else if (a == "--measure-idle")
            o.measure_idle = true;
        else if (a == "--rounds")
            o.rounds = number(1);
        else if (a == "--size") {
            const std::string v = value();
            if (std::sscanf(v.c_str(), "%dx%d", &o.width, &o.height) != 2 || o.width < 1 ||
                o.height < 1)
                usage(("--size " + v + ": expected WxH").c_str());
        } else
            usage(("unknown option " + a).c_str());
    }
    return o;
}

// The rank's slab: owned planes [z0, z1) plus ghost planes [z0 - 1, z0) and [z1, z1 + 2),
// clipped to the grid. Fields are x fastest over (n, n, planes).
struct Slab {
    int n = 0, z0 = 0, z1 = 0, lo = 0, hi = 0;  // [lo, hi): planes stored
    std::vector<float> u, v, u2, v2;
    std::size_t at(int x, int y, int z) const {
        return static_cast<std::size_t>(x) +
               static_cast<std::size_t>(n) * (y + static_cast<std::size_t>(n) * (z - lo));
    }
};

// Deterministic initial state: U = 1, V = 0, with V seeded in a few cubes, a pure function of the
// global voxel so that every decomposition starts from the same field.
void init(Slab& s) {
    const std::size_t plane = static_cast<std::size_t>(s.n) * s.n;
    // 4 floats past the last plane: Tessera's SIMD kernels may read 16 bytes past a block.
    s.u.assign(plane * (s.hi - s.lo) + 4, 1.0f);
    s.v.assign(plane * (s.hi - s.lo) + 4, 0.0f);
    const int c[][3] = {{30, 30, 30}, {60, 40, 50}, {45, 65, 70}, {25, 60, 20}, {70, 70, 35}};
    for (int z = s.lo; z < s.hi; ++z)
        for (int y = 0; y < s.n; ++y)
            for (int x = 0; x < s.n; ++x) {
                for (const auto& p : c) {
                    const int r = s.n / 16 + 1;
                    const int px = p[0] * s.n / 96, py = p[1] * s.n / 96, pz = p[2] * s.n / 96;
                    if (std::abs(x - px) <= r && std::abs(y - py) <= r && std::abs(z - pz) <= r) {
                        const unsigned h = (x * 73856093u) ^ (y * 19349663u) ^ (z * 83492791u);
                        s.u[s.at(x, y, z)] = 0.5f;
                        s.v[s.at(x, y, z)] = 0.25f + 0.01f * static_cast<float>(h % 100) / 100.0f;
                    }
                }
            }
    s.u2 = s.u;
    s.v2 = s.v;
}

// Fills the ghost planes from the neighbours (one below, two above).
void exchange(Slab& s, int rank, int ranks) {
    const int plane = s.n * s.n;
    std::vector<MPI_Request> req;
    auto post = [&](std::vector<float>& f, int z, int count, int peer, bool send, int tag) {
        req.emplace_back();
        float* p = f.data() + s.at(0, 0, z);
        if (send)
            MPI_Isend(p, count * plane, MPI_FLOAT, peer, tag, MPI_COMM_WORLD, &req.back());
        else
            MPI_Irecv(p, count * plane, MPI_FLOAT, peer, tag, MPI_COMM_WORLD, &req.back());
    };
    for (int f = 0; f < 2; ++f) {
        std::vector<float>& field = f == 0 ? s.u : s.v;
        if (rank > 0) {
            post(field, s.z0, std::min(2, s.z1 - s.z0), rank - 1, true,
                 10 + f);  // my first planes: their high ghosts
            post(field, s.z0 - 1, 1, rank - 1, false, 20 + f);  // their last plane: my low ghost
        }
        if (rank + 1 < ranks) {
            post(field, s.z1 - 1, 1, rank + 1, true, 20 + f);
            post(field, s.z1, std::min(2, s.hi - s.z1), rank + 1, false, 10 + f);
        }
    }
    MPI_Waitall(static_cast<int>(req.size()), req.data(), MPI_STATUSES_IGNORE);
}

// One explicit Euler step of Gray-Scott with a 7-point Laplacian, zero-flux boundaries.
void step(Slab& s) {
    const float du = 0.16f, dv = 0.08f, feed = 0.035f, kill = 0.065f;
    const int n = s.n;
    for (int z = s.z0; z < s.z1; ++z)
        for (int y = 0; y < n; ++y)
            for (int x = 0; x < n; ++x) {
                auto lap = [&](const std::vector<float>& f) {
                    const float c = f[s.at(x, y, z)];
                    const float xm = f[s.at(x > 0 ? x - 1 : x, y, z)],
                                xp = f[s.at(x + 1 < n ? x + 1 : x, y, z)];
                    const float ym = f[s.at(x, y > 0 ? y - 1 : y, z)],
                                yp = f[s.at(x, y + 1 < n ? y + 1 : y, z)];
                    const float zm = f[s.at(x, y, z > 0 ? z - 1 : z)],
                                zp = f[s.at(x, y, z + 1 < n ? z + 1 : z)];
                    return ((xm + xp) + (ym + yp)) + (zm + zp) - 6.0f * c;
                };
                const std::size_t i = s.at(x, y, z);
                const float u = s.u[i], v = s.v[i], uvv = u * v * v;
                s.u2[i] = u + (du * lap(s.u) - uvv + feed * (1.0f - u));
                s.v2[i] = v + (dv * lap(s.v) + uvv - (feed + kill) * v);
            }
    std::swap(s.u, s.u2);
    std::swap(s.v, s.v2);
}

tessera::render::TransferFunction v_transfer_function() {
    tessera::render::TransferFunction tf;
    tf.color = {
        {0.0, 0.1, 0.1, 0.4}, {0.15, 0.1, 0.5, 0.9}, {0.25, 0.9, 0.9, 0.3}, {0.4, 1.0, 0.3, 0.1}};
    tf.opacity = {{0.0, 0.0}, {0.08, 0.0}, {0.2, 0.08}, {0.4, 0.5}};
    tf.unit_distance = 1.0;
    return tf;
}

void write_image(const std::string& path, const FrameResult& frame, int width, int height) {
    const std::string temp = path + ".tmp.png";
    std::unique_ptr<OIIO::ImageOutput> out = OIIO::ImageOutput::create(path);
    if (!out) throw std::runtime_error(path + ": " + OIIO::geterror());
    const bool exr = path.size() > 4 && path.compare(path.size() - 4, 4, ".exr") == 0;
    OIIO::ImageSpec spec(width, height, exr ? 4 : 3,
                         exr ? OIIO::TypeDesc::FLOAT : OIIO::TypeDesc::UINT8);
    std::vector<std::uint8_t> rgb = tessera::composite::to_rgb8(frame.rgba);
    const std::string tmp = path + ".tmp";
    if (!out->open(tmp, spec) ||
        !(exr ? out->write_image(OIIO::TypeDesc::FLOAT, frame.rgba.data())
              : out->write_image(OIIO::TypeDesc::UINT8, rgb.data())) ||
        !out->close()) {
        throw std::runtime_error(path + ": " + out->geterror());
    }
    std::rename(tmp.c_str(), path.c_str());
}

// The field as a raw file (each rank writes its planes) and a tessera config with the same scene.
void dump(const Slab& s, const FrameSettings& fs, const Options& o, const Index3& block_size,
          int rank) {
    const std::string raw = o.out + "/v_" + std::to_string(o.n) + "x" + std::to_string(o.n) + "x" +
                            std::to_string(o.n) + "_float32.raw";
    if (rank == 0) std::ofstream(raw, std::ios::binary | std::ios::trunc);
    MPI_Barrier(MPI_COMM_WORLD);
    {
        std::fstream f(raw, std::ios::binary | std::ios::in | std::ios::out);
        const std::size_t plane = static_cast<std::size_t>(s.n) * s.n;
        f.seekp(static_cast<std::streamoff>(plane * s.z0 * sizeof(float)));
        f.write(reinterpret_cast<const char*>(s.v.data() + s.at(0, 0, s.z0)),
                static_cast<std::streamsize>(plane * (s.z1 - s.z0) * sizeof(float)));
    }
    if (rank != 0) return;
    std::ofstream c(o.out + "/dump.toml");
    auto v3 = [](tessera::render::Vec3 v) { return fmt::format("[{}, {}, {}]", v.x, v.y, v.z); };
    c << "[volume]\npath = \"" << raw << "\"\n[transfer_function]\ncolor = [";
    const auto& tf = fs.transfer_function;
    for (size_t i = 0; i < tf.color.size(); ++i) {
        c << (i ? ", " : "")
          << fmt::format("[{}, {}, {}, {}]", tf.color[i].x, tf.color[i].r, tf.color[i].g,
                         tf.color[i].b);
    }
    c << "]\nopacity = [";
    for (size_t i = 0; i < tf.opacity.size(); ++i) {
        c << (i ? ", " : "") << fmt::format("[{}, {}]", tf.opacity[i].x, tf.opacity[i].alpha);
    }
    c << "]\nunit_distance = " << fmt::format("{}", tf.unit_distance)
      << "\n[camera]\nposition = " << v3(fs.camera.position)
      << "\nlook_at = " << v3(fs.camera.look_at) << "\nup = " << v3(fs.camera.up)
      << "\nfov_deg = " << fmt::format("{}", fs.camera.fov_deg) << "\n[image]\nwidth = " << fs.width
      << "\nheight = " << fs.height << "\n[decomposition]\ntile_size = [" << fs.tile_width << ", "
      << fs.tile_height << "]\nblock_size = [" << block_size[0] << ", " << block_size[1] << ", "
      << block_size[2]
      << "]\n[render]\ntermination_alpha = " << fmt::format("{}", fs.termination_alpha)
      << "\nopacity_threshold = " << fmt::format("{}", fs.opacity_threshold) << "\n";
}

double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0 : v[v.size() / 2];
}

// The rank's slab of the grid, initialized.
Slab make_slab(const Options& o, int rank, int ranks) {
    if (o.n % ranks != 0 || (o.n / ranks) % o.blocks_per_rank != 0 ||
        o.n / ranks / o.blocks_per_rank < 2) {
        usage(("--n " + std::to_string(o.n) + " must split into " + std::to_string(ranks) +
               " ranks x " + std::to_string(o.blocks_per_rank) + " blocks of at least 2 planes")
                  .c_str());
    }
    Slab s;
    s.n = o.n;
    s.z0 = rank * (o.n / ranks);
    s.z1 = s.z0 + o.n / ranks;
    s.lo = std::max(0, s.z0 - 1);
    s.hi = std::min(o.n, s.z1 + 2);
    init(s);
    return s;
}

// Runs `count` simulation steps; appends each one's seconds to `times` if given.
void run_steps(Slab& s, int rank, int ranks, int count, std::vector<double>* times) {
    for (int i = 0; i < count; ++i) {
        const auto t0 = std::chrono::steady_clock::now();
        exchange(s, rank, ranks);
        step(s);
        if (times) {
            times->push_back(
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
        }
    }
}

// --measure-idle: what an idle renderer (made, its workers and MPI progress agent running, no
// frame) costs the simulation's steps. Rounds alternate without and with a renderer, so that
// drifts of the host's speed hit both alike; each round's ratio is its median step with the
// renderer over the mean of the medians without it just before and after. Prints the median
// ratio over the rounds and its spread.
void measure_idle(const Options& o, Slab& s, int rank, int ranks,
                  const tessera::render::VolumeDesc& desc, Index3 block_size) {
    const int per_round = std::max(1, o.steps / o.rounds);
    run_steps(s, rank, ranks, per_round, nullptr);  // warm-up
    std::vector<double> without(static_cast<size_t>(o.rounds) + 1),
        with(static_cast<size_t>(o.rounds));
    auto round_median = [&](std::vector<double>& out, size_t i) {
        std::vector<double> times;
        run_steps(s, rank, ranks, per_round, &times);
        out[i] = median(times);
    };
    round_median(without, 0);
    for (int r = 0; r < o.rounds; ++r) {
        {
            InSituRenderer idle(MPI_Comm_c2f(MPI_COMM_WORLD), desc, block_size);
            round_median(with, size_t(r));
        }
        round_median(without, size_t(r) + 1);
    }
    std::vector<double> ratios;
    for (int r = 0; r < o.rounds; ++r) {
        ratios.push_back(with[size_t(r)] / (0.5 * (without[size_t(r)] + without[size_t(r) + 1])));
    }
    std::vector<double> sorted = ratios;
    std::sort(sorted.begin(), sorted.end());
    if (rank != 0) return;
    std::printf(
        "gray_scott: %d ranks, %d^3, %d rounds of %d steps without and with Tessera idle: median "
        "step %.3f ms without, %.3f ms with; ratio median %.3f (min %.3f, quartiles %.3f-%.3f, "
        "max %.3f)\n",
        ranks, o.n, o.rounds, per_round, median(without) * 1e3, median(with) * 1e3,
        sorted[sorted.size() / 2], sorted.front(), sorted[sorted.size() / 4],
        sorted[(3 * sorted.size()) / 4], sorted.back());
}

// The renderer's settings for the V field.
FrameSettings scene(const InSituRenderer& renderer, const Options& o) {
    FrameSettings fs = renderer.default_settings();
    fs.transfer_function = v_transfer_function();
    fs.width = o.width;
    fs.height = o.height;
    fs.tile_width = 64;
    fs.tile_height = 64;
    // No early ray termination and culling only of fully opaque pixels: the frames then do not
    // depend on the rank count beyond one 8-bit level (at 0.99, the CLI's default, the
    // documented tolerance is 3 levels: docs/compositing.md#tolerance).
    fs.termination_alpha = 1.0f;
    fs.opacity_threshold = 1.0f;
    return fs;
}

// Hands this rank's blocks over in place: the slab's planes split into blocks_per_rank blocks.
void hand_over(InSituRenderer& renderer, const Slab& s, const Options& o, int rank) {
    std::vector<tessera::composite::AppBlock> blocks;
    for (int b = 0; b < o.blocks_per_rank; ++b) {
        const int id = rank * o.blocks_per_rank + b;
        const tessera::render::BlockExtent& e = renderer.layout().extent(id);
        blocks.push_back({id, s.v.data() + s.at(0, 0, static_cast<int>(e.voxel_lo[2])), e.voxel_lo,
                          e.voxel_dims(), true});
    }
    renderer.set_blocks(std::move(blocks));  // the fields swap every step: hand over again
}

// The simulation with a frame every --every steps (and the --dump-step frame), rendered
// blocking or, with --async, overlapped with the next steps.
void simulate_and_render(const Options& o, Slab& s, int rank, int ranks,
                         const tessera::render::VolumeDesc& desc, Index3 block_size) {
    InSituRenderer renderer(MPI_Comm_c2f(MPI_COMM_WORLD), desc, block_size);
    const FrameSettings fs = scene(renderer, o);
    std::future<FrameResult> pending;
    int pending_frame = -1;
    auto write = [&](const FrameResult& r, const std::string& name) {
        if (renderer.is_output_rank()) write_image(o.out + "/" + name, r, o.width, o.height);
    };
    auto finish = [&] {
        if (pending_frame < 0) return;
        write(pending.get(), fmt::format("frame_{:04d}.png", pending_frame));
        pending_frame = -1;
    };
    for (int t = 1; t <= o.steps; ++t) {
        run_steps(s, rank, ranks, 1, nullptr);
        exchange(s, rank, ranks);  // the ghosts Tessera reads are this step's
        const bool frame = o.every > 0 && t % o.every == 0;
        if (!frame && t != o.dump_step) continue;
        hand_over(renderer, s, o, rank);
        const int index = o.every > 0 ? t / o.every : 0;
        finish();
        if (t == o.dump_step) {
            const FrameResult r = renderer.render(fs);
            dump(s, fs, o, renderer.layout().block_size(), rank);
            write(r, "dump.exr");
            continue;
        }
        if (o.async) {
            pending = renderer.render_async(fs);  // the next steps overlap this frame
            pending_frame = index;
        } else {
            write(renderer.render(fs), fmt::format("frame_{:04d}.png", index));
        }
        if (rank == 0) std::printf("gray_scott: step %d, frame %d\n", t, index);
    }
    finish();
}

}  // namespace

int main(int argc, char** argv) {
    int provided = 0;
    MPI_Init_thread(&argc, &argv, MPI_THREAD_MULTIPLE, &provided);
    int rank = 0, ranks = 1;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank);
    MPI_Comm_size(MPI_COMM_WORLD, &ranks);
    try {
        const Options o = parse(argc, argv);
        Slab s = make_slab(o, rank, ranks);
        const tessera::render::VolumeDesc desc{
            {o.n, o.n, o.n}, {1, 1, 1}, tessera::render::ScalarType::Float32};
        // Tessera's blocks: the slab's planes split into blocks_per_rank blocks.
        const Index3 block_size{o.n, o.n, o.n / ranks / o.blocks_per_rank};
        if (o.measure_idle) {
            measure_idle(o, s, rank, ranks, desc, block_size);
        } else {
            simulate_and_render(o, s, rank, ranks, desc, block_size);
        }
    } catch (const std::exception& e) {
        std::fprintf(stderr, "gray_scott: rank %d: %s\n", rank, e.what());
        MPI_Abort(MPI_COMM_WORLD, dynamic_cast<const tessera::InputError*>(&e) ? 2 : 1);
    }
    MPI_Finalize();
    return 0;
}
