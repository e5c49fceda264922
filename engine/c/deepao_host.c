/* Reference C host for DeepAO shader packs (C99, libepoxy + EGL, headless).
 *
 *   deepao_host PACK_DIR --size W H --radius R --depth depth.f32 --normal normal.f32
 *               --out ao.f32 [--fov-y DEG] [--flip-y] [--turns 1|2] [--time]
 *
 * depth.f32: W*H float32 (linear view depth, 0 = background), normal.f32: W*H*3 float32
 * (view-space normals), both row 0 first as in the pack's texel order; ao.f32: W*H float32.
 * Loads pack.json, creates a headless EGL context, uploads the inputs, runs every pass as the
 * pack describes (see engine/inference/pack.py) and writes the AO. A pack whose model takes a
 * classical AO prior renders it with its own passes (fragment passes with constant
 * "uniforms" and a "radius_scale"), which need the camera: --fov-y. Every GL call is checked;
 * a bad pack or input gives a message and a non-zero exit. --time prints GL-timer ms per pass.
 * --turns 2 runs the network a second time on the view mirrored left to right and writes the
 * mean of the two AOs (pack.json "turns": the first AO blitted aside, the network passes again
 * with u_mirror_x = 1, the classical prior's not, then the pack's mean pass).
 */
#include <epoxy/egl.h>
#include <epoxy/gl.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "json.h"

#define MAX_TEX 512
#define MAX_PASS 256

static void die(const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "deepao_host: error: ");
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
    exit(1);
}

static void check_gl(const char *what, const char *file, int line) {
    GLenum e = glGetError();
    if (e != GL_NO_ERROR) die("GL error 0x%04x after %s (%s:%d)", e, what, file, line);
}
#define GL(call) do { call; check_gl(#call, __FILE__, __LINE__); } while (0)

static char *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *buf = malloc((size_t)n + 1);
    if (!buf || fread(buf, 1, (size_t)n, f) != (size_t)n) { fclose(f); free(buf); return NULL; }
    fclose(f);
    buf[n] = 0;
    if (len) *len = (size_t)n;
    return buf;
}

static const char *jstr(const jval *o, const char *k, const char *where) {
    jval *v = json_get(o, k);
    if (!v || v->type != J_STR) die("pack.json: %s needs a string '%s'", where, k);
    return v->str;
}

static double jnum(const jval *o, const char *k, const char *where) {
    jval *v = json_get(o, k);
    if (!v || v->type != J_NUM) die("pack.json: %s needs a number '%s'", where, k);
    return v->num;
}

/* ------------------------------------------------------------------------------- EGL */
static void make_context(int need_compute) {
    EGLDisplay dpy = EGL_NO_DISPLAY;
    if (epoxy_has_egl_extension(EGL_NO_DISPLAY, "EGL_MESA_platform_surfaceless"))
        dpy = eglGetPlatformDisplayEXT(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, NULL);
    if (dpy == EGL_NO_DISPLAY) dpy = eglGetDisplay(EGL_DEFAULT_DISPLAY);
    if (dpy == EGL_NO_DISPLAY || !eglInitialize(dpy, NULL, NULL))
        die("no EGL display (tried surfaceless and default): 0x%x", eglGetError());
    if (!eglBindAPI(EGL_OPENGL_API)) die("eglBindAPI(EGL_OPENGL_API) failed");
    /* EGL_SURFACE_TYPE defaults to EGL_WINDOW_BIT; we draw into textures only */
    EGLint cfg_attr[] = {EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_SURFACE_TYPE, 0, EGL_NONE};
    EGLConfig cfg;
    EGLint n = 0;
    if (!eglChooseConfig(dpy, cfg_attr, &cfg, 1, &n) || n < 1) die("no EGL config for OpenGL");
    EGLint ctx_attr[] = {EGL_CONTEXT_MAJOR_VERSION, need_compute ? 4 : 3,
                         EGL_CONTEXT_MINOR_VERSION, need_compute ? 3 : 3,
                         EGL_CONTEXT_OPENGL_PROFILE_MASK, EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT,
                         EGL_NONE};
    EGLContext ctx = eglCreateContext(dpy, cfg, EGL_NO_CONTEXT, ctx_attr);
    if (ctx == EGL_NO_CONTEXT)
        die("could not create an OpenGL %s core context (0x%x)", need_compute ? "4.3" : "3.3",
            eglGetError());
    if (!eglMakeCurrent(dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, ctx))
        die("eglMakeCurrent (surfaceless) failed: 0x%x", eglGetError());
}

/* ------------------------------------------------------------------------- shaders */
static GLuint compile(GLenum stage, const char *src, const char *name) {
    GLuint s = glCreateShader(stage);
    glShaderSource(s, 1, &src, NULL);
    glCompileShader(s);
    GLint ok = 0;
    glGetShaderiv(s, GL_COMPILE_STATUS, &ok);
    if (!ok) {
        char log[4096];
        glGetShaderInfoLog(s, sizeof log, NULL, log);
        die("shader %s failed to compile:\n%s", name, log);
    }
    return s;
}

static void link(GLuint prog, const char *name) {
    glLinkProgram(prog);
    GLint ok = 0;
    glGetProgramiv(prog, GL_LINK_STATUS, &ok);
    if (!ok) {
        char log[4096];
        glGetProgramInfoLog(prog, sizeof log, NULL, log);
        die("program %s failed to link:\n%s", name, log);
    }
    check_gl("link", __FILE__, __LINE__);
}

/* ------------------------------------------------------------------------ textures */
typedef struct { char name[128]; GLuint tex; int level; GLenum fmt; int w, h; } texture;
#define PACK_VERSION 6
static texture textures[MAX_TEX];
static int n_textures = 0;

/* Intermediate tensors are sampled through the bilinear filter (pooling and upsampling,
 * pack version 2 and later): LINEAR filtering and CLAMP_TO_EDGE. Inputs and the output use
 * NEAREST. */
static GLuint make_tex(int w, int h, GLenum internal, GLenum format, const void *data,
                       GLint filter) {
    GLuint t;
    GL(glGenTextures(1, &t));
    GL(glBindTexture(GL_TEXTURE_2D, t));
    GL(glTexImage2D(GL_TEXTURE_2D, 0, (GLint)internal, w, h, 0, format, GL_FLOAT, data));
    GL(glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, filter));
    GL(glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, filter));
    GL(glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE));
    GL(glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE));
    return t;
}

static texture *find_tex(const char *name) {
    for (int i = 0; i < n_textures; i++)
        if (!strcmp(textures[i].name, name)) return &textures[i];
    die("pack.json: texture '%s' is not declared", name);
    return NULL;
}

/* bind a pass's "samplers" ([uniform, texture] in unit order) to units 0, 1, ... of prog */
static void bind_samplers(GLuint prog, const jval *samplers) {
    int unit = 0;
    for (const jval *s = samplers ? samplers->child : NULL; s; s = s->next, unit++) {
        texture *t = find_tex(json_at(s, 1)->str);
        GLint loc = glGetUniformLocation(prog, json_at(s, 0)->str);
        GL(glActiveTexture(GL_TEXTURE0 + unit));
        GL(glBindTexture(GL_TEXTURE_2D, t->tex));
        if (loc >= 0) GL(glUniform1i(loc, unit));
    }
}

static void size_of_level(const jval *lv, int pw, int ph, int w, int h, int *ow, int *oh) {
    if (lv->type == J_STR && !strcmp(lv->str, "image")) { *ow = w; *oh = h; return; }
    /* a half-resolution prior's passes: half the image, rounded up */
    if (lv->type == J_STR && !strcmp(lv->str, "half")) { *ow = (w + 1) / 2; *oh = (h + 1) / 2; return; }
    if (lv->type != J_NUM || lv->num < 0 || lv->num > 16) die("pack.json: bad level");
    *ow = pw >> (int)lv->num;
    *oh = ph >> (int)lv->num;
}

static float *read_floats(const char *path, size_t count, const char *what) {
    size_t len = 0;
    char *b = read_file(path, &len);
    if (!b) die("cannot read %s file %s", what, path);
    if (len != count * 4)
        die("%s file %s has %zu bytes; --size needs %zu (%zu float32)", what, path, len,
            count * 4, count);
    return (float *)b;
}

static int cmp_float(const void *a, const void *b) {
    float x = *(const float *)a, y = *(const float *)b;
    return (x > y) - (x < y);
}

/* pack.json "projection" (engine/footprint.py ortho_depth_offset): with z0 the depth where the
 * training focal length's pixel spacing is the orthographic one, the offset that puts the
 * median geometry depth at z0 and no surface nearer than z0 / 4; 0 without geometry */
static double ortho_depth_offset(const float *depth, size_t n, double z0) {
    float *g = malloc(n * sizeof *g);
    if (!g) die("out of memory");
    size_t m = 0;
    for (size_t i = 0; i < n; i++)
        if (isfinite(depth[i]) && depth[i] >= 1.17549435e-38f) g[m++] = depth[i];
    double off = 0;
    if (m) {
        qsort(g, m, sizeof *g, cmp_float);
        double med = m % 2 ? g[m / 2] : 0.5 * ((double)g[m / 2 - 1] + g[m / 2]);
        double a = z0 - med, b = 0.25 * z0 - g[0];
        off = a > b ? a : b;
    }
    free(g);
    return off;
}

int main(int argc, char **argv) {
    const char *pack_dir = NULL, *depth_path = NULL, *normal_path = NULL, *out_path = NULL;
    int w = 0, h = 0, flip_y = 0, timing = 0, turns = 1;
    double radius = 0, fov_y = 0;   /* fov_y 0: the network gets R as given */
    double ortho_height = 0;        /* > 0: an orthographic camera of this view height */
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--size") && i + 2 < argc) { w = atoi(argv[++i]); h = atoi(argv[++i]); }
        else if (!strcmp(argv[i], "--radius") && i + 1 < argc) radius = atof(argv[++i]);
        else if (!strcmp(argv[i], "--fov-y") && i + 1 < argc) fov_y = atof(argv[++i]);
        else if (!strcmp(argv[i], "--ortho-height") && i + 1 < argc) ortho_height = atof(argv[++i]);
        else if (!strcmp(argv[i], "--depth") && i + 1 < argc) depth_path = argv[++i];
        else if (!strcmp(argv[i], "--normal") && i + 1 < argc) normal_path = argv[++i];
        else if (!strcmp(argv[i], "--out") && i + 1 < argc) out_path = argv[++i];
        else if (!strcmp(argv[i], "--flip-y")) flip_y = 1;
        else if (!strcmp(argv[i], "--time")) timing = 1;
        else if (!strcmp(argv[i], "--turns") && i + 1 < argc) {
            char *end;
            long t = strtol(argv[++i], &end, 10);
            if (*end || (t != 1 && t != 2))
                die("--turns %s: expected 1 or 2 (2: the network also on the mirror image, "
                    "the mean of both)", argv[i]);
            turns = (int)t;
        }
        else if (!strcmp(argv[i], "--help")) {
            printf("usage: deepao_host PACK_DIR --size W H --radius R --depth depth.f32 "
                   "--normal normal.f32 --out ao.f32 [--fov-y DEG | --ortho-height H] [--flip-y] "
                   "[--turns 1|2] [--time]\n"
                   "  --fov-y: the camera's vertical FOV; with it the network gets R scaled "
                   "for the image's focal length (pack.json footprint); a pack with a "
                   "classical prior needs it (its prior passes reconstruct positions)\n"
                   "  --ortho-height: an orthographic camera instead, its view height in "
                   "world units (pack.json projection)\n"
                   "  --turns 2: the network also on the view mirrored left to right, the mean "
                   "of both written (pack.json turns; the network's cost twice)\n");
            return 0;
        } else if (argv[i][0] != '-' && !pack_dir) pack_dir = argv[i];
        else die("unknown or incomplete argument '%s' (see --help)", argv[i]);
    }
    if (!pack_dir || !depth_path || !normal_path || !out_path || (w == 0 && h == 0))
        die("need PACK_DIR, --size W H, --depth, --normal and --out (see --help)");
    if (w < 1 || h < 1 || w > 16384 || h > 16384)
        die("--size %d %d: width and height must be whole numbers in 1..16384", w, h);
    if (!(radius > 0) || !isfinite(radius)) die("--radius must be a finite number > 0");
    if (fov_y != 0 && !(fov_y > 0 && fov_y < 180)) die("--fov-y must be in (0, 180) degrees");
    if (ortho_height != 0 && !(ortho_height > 0 && isfinite(ortho_height)))
        die("--ortho-height must be a finite number > 0 (world units)");
    if (ortho_height > 0 && fov_y != 0) die("pass --fov-y or --ortho-height, not both");

    char path[4096];
    snprintf(path, sizeof path, "%s/pack.json", pack_dir);
    char *text = read_file(path, NULL);
    if (!text) die("cannot read %s", path);
    char err[256];
    jval *doc = json_parse(text, err, sizeof err);
    if (!doc) die("%s: %s", path, err);
    if (strcmp(jstr(doc, "format", "the pack"), "deepao-pack") ||
        jnum(doc, "version", "the pack") != PACK_VERSION)
        die("%s: not a deepao-pack version %d (format/version)", path, PACK_VERSION);
    double world_radius = radius;   /* classical passes: R as given (times radius_scale) */
    /* footprint (engine/footprint.py): the network gets R·(f / train_focal_px)^exponent,
     * f = H / (2 tan(fov_y / 2)) the image's focal length in pixels; R where unrecorded */
    const jval *fp = json_get(doc, "footprint");
    const jval *f_train = fp ? json_get(fp, "train_focal_px") : NULL;
    const jval *f_exp = fp ? json_get(fp, "exponent") : NULL;
    if (ortho_height == 0 && fov_y > 0 && f_train && f_train->type == J_NUM && f_exp && f_exp->type == J_NUM) {
        double f = h / (2.0 * tan(fov_y * 3.14159265358979323846 / 360.0));
        radius *= pow(f / f_train->num, f_exp->num);
    }
    const jval *prior = json_get(doc, "prior");
    if (prior && prior->type != J_NULL && fov_y == 0 && ortho_height == 0)
        die("%s: this model renders a classical AO prior (pack.json 'prior': %s %s), which "
            "needs the camera: pass --fov-y DEG or --ortho-height H", path, jstr(prior, "method", "prior"),
            jstr(prior, "preset", "prior"));
    const char *target = jstr(doc, "target", "the pack");
    int compute = !strcmp(target, "compute");
    if (!compute && strcmp(target, "fragment")) die("%s: unknown target '%s'", path, target);
    /* store "buffer": compute output k goes to the storage buffer at binding k, which is
     * copied into the output texture after the dispatch (see pack.py) */
    const char *store = jstr(doc, "store", "the pack");
    int staged = !strcmp(store, "buffer");
    if (!staged && strcmp(store, "image")) die("%s: unknown store '%s'", path, store);
    if (staged && !compute) die("%s: store 'buffer' needs the compute target", path);
    GLuint staging[8] = {0};
    GLsizeiptr staging_bytes[8] = {0};
    int multiple = (int)jnum(doc, "multiple", "the pack");
    if (multiple < 1 || multiple > 65536) die("%s: bad 'multiple'", path);
    int pw = w + (multiple - w % multiple) % multiple, ph = h + (multiple - h % multiple) % multiple;

    make_context(compute);
    /* weights */
    jval *wj = json_get(doc, "weights");
    snprintf(path, sizeof path, "%s/%s", pack_dir, jstr(wj, "file", "weights"));
    size_t blob_len = 0;
    char *blob = read_file(path, &blob_len);
    if (!blob) die("weights file %s is missing", path);
    if ((double)blob_len != jnum(wj, "bytes", "weights"))
        die("%s: %zu bytes, pack.json says %.0f", path, blob_len, jnum(wj, "bytes", "weights"));

    /* inputs and output */
    float *depth = read_floats(depth_path, (size_t)w * h, "depth");
    float *normal = read_floats(normal_path, (size_t)w * h * 3, "normal");
    double depth_offset = 0;        /* the network's input shift (pack.json projection) */
    if (ortho_height > 0) {
        const jval *f_o = fp ? json_get(fp, "ortho_focal_px") : NULL;
        if (!f_o || f_o->type != J_NUM || !(f_o->num > 0))
            die("%s: footprint.ortho_focal_px missing: a pack from before orthographic "
                "support; rebuild it", path);
        depth_offset = ortho_depth_offset(depth, (size_t)w * h, f_o->num * ortho_height / h);
    }
    snprintf(textures[0].name, 128, "input:depth");
    textures[0].tex = make_tex(w, h, GL_R32F, GL_RED, depth, GL_NEAREST);
    snprintf(textures[1].name, 128, "input:normal");
    textures[1].tex = make_tex(w, h, GL_RGB32F, GL_RGB, normal, GL_NEAREST);
    snprintf(textures[2].name, 128, "ao");
    textures[2].tex = make_tex(w, h, GL_R32F, GL_RED, NULL, GL_NEAREST);
    textures[2].fmt = GL_R32F;
    textures[2].w = w;
    textures[2].h = h;
    n_textures = 3;
    jval *tj = json_get(doc, "textures");
    for (jval *t = tj ? tj->child : NULL; t; t = t->next) {
        if (n_textures >= MAX_TEX) die("too many textures");
        texture *x = &textures[n_textures++];
        snprintf(x->name, sizeof x->name, "%s", t->key);
        x->level = (int)jnum(t, "level", t->key);
        const char *fmt = jstr(t, "format", t->key);
        const jval *size = json_get(t, "size");
        if (size && size->type == J_STR) {
            /* a classical pass's whole texture (the prior, what its denoise reads, a
             * half-resolution prior's intermediates): R32F, RG32F (AO and depth, pack version
             * 6) or RGBA32F at the image size or half of it, sampled NEAREST */
            int half = !strcmp(size->str, "half");
            if (!half && strcmp(size->str, "image"))
                die("pack.json: texture %s: size '%s' (expected image or half)", t->key, size->str);
            int rgba = !strcmp(fmt, "rgba32f"), rg = !strcmp(fmt, "rg32f");
            if (!rgba && !rg && strcmp(fmt, "r32f"))
                die("pack.json: texture %s: whole-image textures are r32f, rg32f or rgba32f",
                    t->key);
            x->fmt = rgba ? GL_RGBA32F : rg ? GL_RG32F : GL_R32F;
            x->w = half ? (w + 1) / 2 : w;
            x->h = half ? (h + 1) / 2 : h;
            x->tex = make_tex(x->w, x->h, x->fmt, rgba ? GL_RGBA : rg ? GL_RG : GL_RED, NULL,
                              GL_NEAREST);
            continue;
        }
        x->fmt = !strcmp(fmt, "rgba16f") ? GL_RGBA16F : GL_RGBA32F;
        x->w = pw >> x->level;
        x->h = ph >> x->level;
        x->tex = make_tex(x->w, x->h, x->fmt, GL_RGBA, NULL, GL_LINEAR);
    }

    /* two turns (pack.json "turns"): the first turn's AO and the mean, R32F at image size */
    const jval *tu = turns == 2 ? json_get(doc, "turns") : NULL;
    texture *first = NULL, *mean = NULL;
    GLuint mean_prog = 0, blit_fbo[2] = {0, 0}, mean_fbo = 0;
    const char *mirror_uniform = "u_mirror_x";
    if (turns == 2) {
        if (!tu || tu->type != J_OBJ)
            die("%s/pack.json: no 'turns' entry: a pack from before two-turn support; rebuild "
                "it (deepao pack) or run --turns 1", pack_dir);
        mirror_uniform = jstr(tu, "mirror_uniform", "turns");
        const char *names[2] = {jstr(tu, "first", "turns"), jstr(tu, "output", "turns")};
        texture *made[2];
        for (int k = 0; k < 2; k++) {
            if (n_textures >= MAX_TEX) die("too many textures");
            texture *x = &textures[n_textures++];
            snprintf(x->name, sizeof x->name, "%s", names[k]);
            x->fmt = GL_R32F;
            x->w = w;
            x->h = h;
            x->tex = make_tex(w, h, GL_R32F, GL_RED, NULL, GL_NEAREST);
            made[k] = x;
        }
        first = made[0];
        mean = made[1];
        const jval *mj = json_get(tu, "mean");
        const jval *msh = mj ? json_get(mj, "shaders") : NULL;
        if (!msh) die("%s/pack.json: turns needs 'mean' with 'shaders'", pack_dir);
        mean_prog = glCreateProgram();
        const char *stages[2] = {"vertex", "fragment"};
        GLenum kinds[2] = {GL_VERTEX_SHADER, GL_FRAGMENT_SHADER};
        for (int s = 0; s < 2; s++) {
            snprintf(path, sizeof path, "%s/%s", pack_dir, jstr(msh, stages[s], "turns mean"));
            char *src = read_file(path, NULL);
            if (!src) die("turns: shader file %s is missing", path);
            GL(glAttachShader(mean_prog, compile(kinds[s], src, path)));
            free(src);
        }
        link(mean_prog, "turns mean");
        GL(glGenFramebuffers(2, blit_fbo));
        GL(glBindFramebuffer(GL_READ_FRAMEBUFFER, blit_fbo[0]));
        GL(glFramebufferTexture2D(GL_READ_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D,
                                  textures[2].tex, 0));
        GL(glBindFramebuffer(GL_DRAW_FRAMEBUFFER, blit_fbo[1]));
        GL(glFramebufferTexture2D(GL_DRAW_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D,
                                  first->tex, 0));
        GL(glGenFramebuffers(1, &mean_fbo));
        GL(glBindFramebuffer(GL_FRAMEBUFFER, mean_fbo));
        GL(glFramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D,
                                  mean->tex, 0));
        if (glCheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE)
            die("turns: the mean's framebuffer is incomplete");
        GL(glBindFramebuffer(GL_FRAMEBUFFER, 0));
    }

    /* passes */
    jval *passes = json_get(doc, "passes");
    int n_pass = json_len(passes);
    if (n_pass < 1 || n_pass > MAX_PASS) die("%s: needs 1..%d passes", path, MAX_PASS);
    GLuint vao;
    GL(glGenVertexArrays(1, &vao));
    GL(glBindVertexArray(vao));
    /* one query per pass and turn, and the mean's */
    GLuint queries[2 * MAX_PASS + 1];
    if (timing) GL(glGenQueries(2 * n_pass + 1, queries));
    /* with --time the whole chain runs twice: the first run warms up (driver JIT) */
    for (int rep = 0; rep < (timing ? 2 : 1); rep++) {
    for (int turn = 0; turn < turns; turn++) {
    if (turn == 1) {    /* the first turn's AO aside: a blit, exact for R32F */
        GL(glBindFramebuffer(GL_READ_FRAMEBUFFER, blit_fbo[0]));
        GL(glBindFramebuffer(GL_DRAW_FRAMEBUFFER, blit_fbo[1]));
        GL(glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, GL_COLOR_BUFFER_BIT, GL_NEAREST));
        GL(glBindFramebuffer(GL_FRAMEBUFFER, 0));
    }
    for (int k = 0; k < n_pass; k++) {
        int timed = timing && rep == 1;
        jval *p = json_at(passes, k);
        const char *name = jstr(p, "name", "a pass");
        /* the second turn: the network's passes only (the prior's output is in place) */
        if (turn == 1 && json_get(p, "uniforms")) continue;
        jval *sh = json_get(p, "shaders");
        GLuint prog = glCreateProgram();
        const char *stages[3] = {"compute", "vertex", "fragment"};
        GLenum kinds[3] = {GL_COMPUTE_SHADER, GL_VERTEX_SHADER, GL_FRAGMENT_SHADER};
        for (int s = 0; s < 3; s++) {
            jval *f = json_get(sh, stages[s]);
            if (!f) continue;
            snprintf(path, sizeof path, "%s/%s", pack_dir, f->str);
            char *src = read_file(path, NULL);
            if (!src) die("pass %s: shader file %s is missing", name, path);
            GLuint so = compile(kinds[s], src, path);
            GL(glAttachShader(prog, so));
            free(src);
        }
        jval *outs = json_get(p, "outputs");
        int n_out = json_len(outs);
        int is_compute = json_get(sh, "compute") != NULL;   /* else a fragment pass */
        if (!is_compute)
            for (int o = 0; o < n_out; o++) {
                char var[16];
                snprintf(var, sizeof var, "o_%d", o);
                GL(glBindFragDataLocation(prog, (GLuint)o, var));
            }
        link(prog, name);
        GL(glUseProgram(prog));
        bind_samplers(prog, json_get(p, "samplers"));
        /* images read with imageLoad (pack version 5): [uniform, texture, binding], bound
         * read-only in the texture's own format */
        jval *im = json_get(p, "images");
        for (jval *s = im ? im->child : NULL; s; s = s->next) {
            jval *tx = json_at(s, 1), *b = json_at(s, 2);
            if (!tx || tx->type != J_STR || !b || b->type != J_NUM || b->num < 0)
                die("pass %s: an 'images' entry must be [uniform, texture, binding]", name);
            texture *t = find_tex(tx->str);
            GL(glBindImageTexture((GLuint)b->num, t->tex, 0, GL_FALSE, 0, GL_READ_ONLY, t->fmt));
        }
        /* size uniforms */
        jval *sizes = json_get(p, "sizes");
        for (jval *s = sizes ? sizes->child : NULL; s; s = s->next) {
            int sw, shh;
            size_of_level(s, pw, ph, w, h, &sw, &shh);
            GLint loc = glGetUniformLocation(prog, s->key);
            if (loc >= 0) GL(glUniform2i(loc, sw, shh));
        }
        GLint loc;
        const jval *rs = json_get(p, "radius_scale");    /* a classical pass: R as given */
        double r = rs && rs->type == J_NUM ? world_radius * rs->num : radius;
        if ((loc = glGetUniformLocation(prog, "u_image_size")) >= 0) GL(glUniform2i(loc, w, h));
        if ((loc = glGetUniformLocation(prog, "u_radius")) >= 0) GL(glUniform1f(loc, (float)r));
        if ((loc = glGetUniformLocation(prog, "u_flip_y")) >= 0) GL(glUniform1i(loc, flip_y));
        if ((loc = glGetUniformLocation(prog, mirror_uniform)) >= 0) GL(glUniform1i(loc, turn));
        if ((loc = glGetUniformLocation(prog, "u_tan_half_fov")) >= 0)
            GL(glUniform1f(loc, ortho_height > 0 ? 0.0f
                                : (float)tan(fov_y * 3.14159265358979323846 / 360.0)));
        if ((loc = glGetUniformLocation(prog, "u_ortho_half_height")) >= 0)
            GL(glUniform1f(loc, (float)(0.5 * ortho_height)));
        if ((loc = glGetUniformLocation(prog, "u_depth_offset")) >= 0)
            GL(glUniform1f(loc, (float)depth_offset));
        if ((loc = glGetUniformLocation(prog, "u_aspect")) >= 0)
            GL(glUniform1f(loc, (float)((double)w / h)));
        const jval *un = json_get(p, "uniforms");     /* a classical pass's constants */
        for (const jval *u = un ? un->child : NULL; u; u = u->next) {
            if (u->type != J_NUM) die("pass %s: uniform %s must be a number", name, u->key);
            if ((loc = glGetUniformLocation(prog, u->key)) >= 0) GL(glUniform1f(loc, (float)u->num));
        }
        /* weights */
        jval *wr = json_get(p, "weights");
        GLuint ubo = 0;
        if (wr && wr->type == J_ARR) {
            size_t off = (size_t)json_at(wr, 0)->num, len = (size_t)json_at(wr, 1)->num;
            if (off + len > blob_len) die("pass %s: weights outside weights.bin", name);
            GLuint bi = glGetUniformBlockIndex(prog, "Weights");
            if (bi == GL_INVALID_INDEX) die("pass %s: shader has no 'Weights' block", name);
            GL(glUniformBlockBinding(prog, bi, 0));
            GL(glGenBuffers(1, &ubo));
            GL(glBindBuffer(GL_UNIFORM_BUFFER, ubo));
            GL(glBufferData(GL_UNIFORM_BUFFER, (GLsizeiptr)len, blob + off, GL_STATIC_DRAW));
            GL(glBindBufferBase(GL_UNIFORM_BUFFER, 0, ubo));
        }
        int ow, oh;
        size_of_level(json_get(p, "dispatch"), pw, ph, w, h, &ow, &oh);
        if (timed) GL(glBeginQuery(GL_TIME_ELAPSED, queries[turn * n_pass + k]));
        if (is_compute) {
            if (staged && n_out > 8) die("pass %s: more than 8 outputs", name);
            for (int o = 0; o < n_out; o++) {
                texture *t = find_tex(json_at(outs, o)->str);
                if (!staged) {
                    GL(glBindImageTexture((GLuint)o, t->tex, 0, GL_FALSE, 0, GL_WRITE_ONLY, t->fmt));
                    continue;
                }
                GLsizeiptr bytes = (GLsizeiptr)t->w * t->h *
                    (t->fmt == GL_R32F ? 4 : t->fmt == GL_RGBA16F ? 8 : 16);
                if (bytes > staging_bytes[o]) {     /* grow binding o's staging buffer */
                    if (staging[o]) GL(glDeleteBuffers(1, &staging[o]));
                    GL(glGenBuffers(1, &staging[o]));
                    GL(glBindBuffer(GL_SHADER_STORAGE_BUFFER, staging[o]));
                    GL(glBufferData(GL_SHADER_STORAGE_BUFFER, bytes, NULL, GL_DYNAMIC_COPY));
                    staging_bytes[o] = bytes;
                }
                GL(glBindBufferBase(GL_SHADER_STORAGE_BUFFER, (GLuint)o, staging[o]));
            }
            int side = 8 * (int)jnum(p, "block", name);  /* pixels per work group side */
            GL(glDispatchCompute((GLuint)((ow + side - 1) / side),
                                 (GLuint)((oh + side - 1) / side), 1));
            GL(glMemoryBarrier(GL_ALL_BARRIER_BITS));
            for (int o = 0; staged && o < n_out; o++) {   /* copy each buffer into its texture */
                texture *t = find_tex(json_at(outs, o)->str);
                GL(glBindBuffer(GL_PIXEL_UNPACK_BUFFER, staging[o]));
                GL(glBindTexture(GL_TEXTURE_2D, t->tex));
                GL(glPixelStorei(GL_UNPACK_ALIGNMENT, 1));
                GL(glTexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, t->w, t->h,
                                   t->fmt == GL_R32F ? GL_RED : GL_RGBA,
                                   t->fmt == GL_RGBA16F ? GL_HALF_FLOAT : GL_FLOAT, NULL));
                GL(glBindBuffer(GL_PIXEL_UNPACK_BUFFER, 0));
            }
        } else {
            GLuint fbo;
            GLenum bufs[16];
            GL(glGenFramebuffers(1, &fbo));
            GL(glBindFramebuffer(GL_FRAMEBUFFER, fbo));
            for (int o = 0; o < n_out && o < 16; o++) {
                texture *t = find_tex(json_at(outs, o)->str);
                GL(glFramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0 + o, GL_TEXTURE_2D,
                                          t->tex, 0));
                bufs[o] = GL_COLOR_ATTACHMENT0 + o;
            }
            GL(glDrawBuffers(n_out, bufs));
            if (glCheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE)
                die("pass %s: framebuffer incomplete", name);
            GL(glViewport(0, 0, ow, oh));
            GL(glDisable(GL_DEPTH_TEST));
            GL(glDisable(GL_BLEND));
            GL(glDisable(GL_CULL_FACE));
            GL(glDrawArrays(GL_TRIANGLES, 0, 3));
            GL(glBindFramebuffer(GL_FRAMEBUFFER, 0));
            GL(glDeleteFramebuffers(1, &fbo));
        }
        if (timed) GL(glEndQuery(GL_TIME_ELAPSED));
        if (ubo) GL(glDeleteBuffers(1, &ubo));
        GL(glUseProgram(0));
        GL(glDeleteProgram(prog));
    }
    }
    if (turns == 2) {   /* the mean of the two turns into the output */
        if (timing && rep == 1) GL(glBeginQuery(GL_TIME_ELAPSED, queries[2 * n_pass]));
        GL(glUseProgram(mean_prog));
        bind_samplers(mean_prog, json_get(json_get(tu, "mean"), "samplers"));
        GL(glBindFramebuffer(GL_FRAMEBUFFER, mean_fbo));
        GL(glViewport(0, 0, w, h));
        GL(glDrawArrays(GL_TRIANGLES, 0, 3));
        GL(glBindFramebuffer(GL_FRAMEBUFFER, 0));
        GL(glUseProgram(0));
        if (timing && rep == 1) GL(glEndQuery(GL_TIME_ELAPSED));
    }
    }
    GL(glFinish());
    if (timing) {
        jval *p;
        double total = 0;
        for (int turn = 0; turn < turns; turn++)
        for (int k = 0; k < n_pass && (p = json_at(passes, k)); k++) {
            if (turn == 1 && json_get(p, "uniforms")) continue;
            GLuint64 ns = 0;
            GL(glGetQueryObjectui64v(queries[turn * n_pass + k], GL_QUERY_RESULT, &ns));
            total += ns / 1e6;
            printf("pass %2d %-24s %8.3f ms (GL timer%s)\n", k, jstr(p, "name", "a pass"),
                   ns / 1e6, turn ? ", second turn" : "");
        }
        if (turns == 2) {
            GLuint64 ns = 0;
            GL(glGetQueryObjectui64v(queries[2 * n_pass], GL_QUERY_RESULT, &ns));
            total += ns / 1e6;
            printf("        %-24s %8.3f ms (GL timer)\n", "mean of the turns", ns / 1e6);
        }
        printf("total %.3f ms (GL timer after a warm-up run; llvmpipe reports 0 for compute)\n",
               total);
    }
    float *ao = malloc((size_t)w * h * 4);
    GL(glBindTexture(GL_TEXTURE_2D, turns == 2 ? mean->tex : textures[2].tex));
    GL(glPixelStorei(GL_PACK_ALIGNMENT, 1));
    GL(glGetTexImage(GL_TEXTURE_2D, 0, GL_RED, GL_FLOAT, ao));
    FILE *f = fopen(out_path, "wb");
    if (!f || fwrite(ao, 4, (size_t)w * h, f) != (size_t)w * h) die("cannot write %s", out_path);
    fclose(f);
    printf("wrote %s (%dx%d, %d %s passes%s, renderer %s)\n", out_path, w, h, n_pass, target,
           turns == 2 ? ", the network's twice (2 turns) and the mean" : "",
           (const char *)glGetString(GL_RENDERER));
    json_free(doc);
    free(text); free(blob); free(depth); free(normal); free(ao);
    return 0;
}
