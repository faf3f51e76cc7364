//! Mesa's OpenGL fixed-function pipeline, opened at run time through EGL on the surfaceless
//! platform (no window system, no GPU needed: llvmpipe), drawing into a framebuffer object.
//!
//! Only what `tests/opengl_fixed_function.rs` needs: legacy lighting state (`glLight`,
//! `glMaterial`, `glLightModel`), client vertex arrays and `glReadPixels`. Every entry point is
//! looked up by name, so the test binary links against nothing and a machine without Mesa's EGL
//! gets an error message instead of a link failure.

pub mod scene;

use libloading::Library;
use std::ffi::{c_char, c_void, CStr, CString};

// EGL types and constants (EGL 1.4 and EGL_MESA_platform_surfaceless).
type EglDisplay = *mut c_void;
type EglConfig = *mut c_void;
type EglContext = *mut c_void;
type EglSurface = *mut c_void;
type EglInt = i32;
type EglBoolean = u32;
type EglEnum = u32;

const EGL_NONE: EglInt = 0x3038;
const EGL_RED_SIZE: EglInt = 0x3024;
const EGL_GREEN_SIZE: EglInt = 0x3023;
const EGL_BLUE_SIZE: EglInt = 0x3022;
const EGL_SURFACE_TYPE: EglInt = 0x3033;
const EGL_PBUFFER_BIT: EglInt = 0x0001;
const EGL_RENDERABLE_TYPE: EglInt = 0x3040;
const EGL_OPENGL_BIT: EglInt = 0x0008;
const EGL_OPENGL_API: EglEnum = 0x30A2;
const EGL_EXTENSIONS: EglInt = 0x3055;
const EGL_PLATFORM_SURFACELESS_MESA: EglEnum = 0x31DD;

// OpenGL 1.x and 3.0 (framebuffer object) constants.
const GL_FRONT: u32 = 0x0404;
const GL_BACK: u32 = 0x0405;
const GL_LIGHTING: u32 = 0x0B50;
const GL_LIGHT0: u32 = 0x4000;
const GL_DEPTH_TEST: u32 = 0x0B71;
const GL_NORMALIZE: u32 = 0x0BA1;
const GL_DITHER: u32 = 0x0BD0;
const GL_CULL_FACE: u32 = 0x0B44;
const GL_LESS: u32 = 0x0201;
const GL_COLOR_BUFFER_BIT: u32 = 0x4000;
const GL_DEPTH_BUFFER_BIT: u32 = 0x0100;
const GL_MODELVIEW: u32 = 0x1700;
const GL_PROJECTION: u32 = 0x1701;
const GL_AMBIENT: u32 = 0x1200;
const GL_DIFFUSE: u32 = 0x1201;
const GL_SPECULAR: u32 = 0x1202;
const GL_POSITION: u32 = 0x1203;
const GL_SPOT_DIRECTION: u32 = 0x1204;
const GL_SPOT_EXPONENT: u32 = 0x1205;
const GL_SPOT_CUTOFF: u32 = 0x1206;
const GL_CONSTANT_ATTENUATION: u32 = 0x1207;
const GL_LINEAR_ATTENUATION: u32 = 0x1208;
const GL_QUADRATIC_ATTENUATION: u32 = 0x1209;
const GL_EMISSION: u32 = 0x1600;
const GL_SHININESS: u32 = 0x1601;
const GL_LIGHT_MODEL_LOCAL_VIEWER: u32 = 0x0B51;
const GL_LIGHT_MODEL_TWO_SIDE: u32 = 0x0B52;
const GL_LIGHT_MODEL_AMBIENT: u32 = 0x0B53;
const GL_SMOOTH: u32 = 0x1D01;
const GL_VERTEX_ARRAY: u32 = 0x8074;
const GL_NORMAL_ARRAY: u32 = 0x8075;
const GL_FLOAT: u32 = 0x1406;
const GL_UNSIGNED_INT: u32 = 0x1405;
const GL_UNSIGNED_BYTE: u32 = 0x1401;
const GL_TRIANGLES: u32 = 0x0004;
const GL_RGBA: u32 = 0x1908;
const GL_RGBA8: u32 = 0x8058;
const GL_DEPTH_COMPONENT24: u32 = 0x81A6;
const GL_FRAMEBUFFER: u32 = 0x8D40;
const GL_RENDERBUFFER: u32 = 0x8D41;
const GL_COLOR_ATTACHMENT0: u32 = 0x8CE0;
const GL_DEPTH_ATTACHMENT: u32 = 0x8D00;
const GL_FRAMEBUFFER_COMPLETE: u32 = 0x8CD5;
const GL_PACK_ALIGNMENT: u32 = 0x0D05;
const GL_RENDERER: u32 = 0x1F01;
const GL_VERSION: u32 = 0x1F02;
const GL_MAX_LIGHTS: u32 = 0x0D31;
const GL_COMPILE: u32 = 0x1300;
const GL_READ_FRAMEBUFFER: u32 = 0x8CA8;
const GL_DRAW_FRAMEBUFFER: u32 = 0x8CA9;
const GL_NEAREST: u32 = 0x2600;

/// Declares a table of entry points and the loader that fills it by name, failing on the first
/// one the implementation does not have.
macro_rules! entry_points {
    ($table:ident { $($name:ident: fn($($arg:ty),*) $(-> $ret:ty)?;)* }) => {
        #[allow(non_snake_case)]
        struct $table {
            $($name: unsafe extern "system" fn($($arg),*) $(-> $ret)?,)*
        }

        impl $table {
            /// # Safety
            /// `lookup` must return null or the address of the function of that name, with the
            /// signature declared here.
            unsafe fn load(lookup: impl Fn(&CStr) -> *const c_void) -> Result<Self, String> {
                // SAFETY: the caller's contract: `lookup` returns each named entry point of the loaded library or null (checked), so each transmute gives the pointer its C signature
                unsafe {
                Ok($table {
                    $($name: {
                        let name = CString::new(stringify!($name)).unwrap();
                        let address = lookup(&name);
                        if address.is_null() {
                            return Err(format!("no entry point {}", stringify!($name)));
                        }
                        std::mem::transmute::<
                            *const c_void,
                            unsafe extern "system" fn($($arg),*) $(-> $ret)?,
                        >(address)
                    },)*
                })
                }
            }
        }
    };
}

entry_points!(Egl {
    eglGetProcAddress: fn(*const c_char) -> *const c_void;
    eglQueryString: fn(EglDisplay, EglInt) -> *const c_char;
    eglInitialize: fn(EglDisplay, *mut EglInt, *mut EglInt) -> EglBoolean;
    eglTerminate: fn(EglDisplay) -> EglBoolean;
    eglChooseConfig: fn(EglDisplay, *const EglInt, *mut EglConfig, EglInt, *mut EglInt) -> EglBoolean;
    eglBindAPI: fn(EglEnum) -> EglBoolean;
    eglCreateContext: fn(EglDisplay, EglConfig, EglContext, *const EglInt) -> EglContext;
    eglDestroyContext: fn(EglDisplay, EglContext) -> EglBoolean;
    eglMakeCurrent: fn(EglDisplay, EglSurface, EglSurface, EglContext) -> EglBoolean;
    eglGetError: fn() -> EglInt;
});

entry_points!(GlFns {
    glGetError: fn() -> u32;
    glGetString: fn(u32) -> *const u8;
    glGetIntegerv: fn(u32, *mut i32);
    glViewport: fn(i32, i32, i32, i32);
    glClearColor: fn(f32, f32, f32, f32);
    glClearDepth: fn(f64);
    glClear: fn(u32);
    glEnable: fn(u32);
    glDisable: fn(u32);
    glDepthFunc: fn(u32);
    glShadeModel: fn(u32);
    glMatrixMode: fn(u32);
    glLoadIdentity: fn();
    glLoadMatrixf: fn(*const f32);
    glLightfv: fn(u32, u32, *const f32);
    glLightf: fn(u32, u32, f32);
    glLightModelfv: fn(u32, *const f32);
    glLightModeli: fn(u32, i32);
    glMaterialfv: fn(u32, u32, *const f32);
    glMaterialf: fn(u32, u32, f32);
    glEnableClientState: fn(u32);
    glVertexPointer: fn(i32, u32, i32, *const c_void);
    glNormalPointer: fn(u32, i32, *const c_void);
    glDrawElements: fn(u32, i32, u32, *const c_void);
    glPixelStorei: fn(u32, i32);
    glReadPixels: fn(i32, i32, i32, i32, u32, u32, *mut c_void);
    glGenFramebuffers: fn(i32, *mut u32);
    glBindFramebuffer: fn(u32, u32);
    glDeleteFramebuffers: fn(i32, *const u32);
    glGenRenderbuffers: fn(i32, *mut u32);
    glBindRenderbuffer: fn(u32, u32);
    glRenderbufferStorage: fn(u32, u32, i32, i32);
    glDeleteRenderbuffers: fn(i32, *const u32);
    glFramebufferRenderbuffer: fn(u32, u32, u32, u32);
    glCheckFramebufferStatus: fn(u32) -> u32;
    glRenderbufferStorageMultisample: fn(u32, i32, u32, i32, i32);
    glBlitFramebuffer: fn(i32, i32, i32, i32, i32, i32, i32, i32, u32, u32);
    glGenLists: fn(i32) -> u32;
    glNewList: fn(u32, u32);
    glEndList: fn();
    glCallList: fn(u32);
    glDeleteLists: fn(u32, i32);
});

/// `glLight` state of one light, in eye coordinates (the modelview is the identity when it is
/// set, so GL stores these values as given).
pub struct GlLight {
    pub ambient: [f32; 4],
    pub diffuse: [f32; 4],
    pub specular: [f32; 4],
    /// w = 1: a positional light at xyz; w = 0: a directional light from direction xyz.
    pub position: [f32; 4],
    pub spot_direction: [f32; 3],
    /// Degrees; 180 for a light that is not a spot.
    pub spot_cutoff: f32,
    pub spot_exponent: f32,
    /// Constant, linear, quadratic.
    pub attenuation: [f32; 3],
}

/// `glMaterial` state of one face.
#[derive(Clone, Copy)]
pub struct GlMaterial {
    pub ambient: [f32; 4],
    pub diffuse: [f32; 4],
    pub specular: [f32; 4],
    pub emission: [f32; 4],
    pub shininess: f32,
}

/// Triangles drawn with one front and one back material.
pub struct Batch {
    pub front: GlMaterial,
    pub back: GlMaterial,
    pub indices: Vec<u32>,
    /// Drawn with GL_CULL_FACE (back faces), as lampa culls them (`Plan::culled_objects`).
    pub cull_back: bool,
}

/// Everything one fixed-function frame needs. Matrices are column-major, as `glLoadMatrixf` takes.
pub struct GlFrame {
    pub width: u32,
    pub height: u32,
    pub background: [f32; 3],
    pub projection: [f32; 16],
    pub modelview: [f32; 16],
    pub global_ambient: [f32; 4],
    pub local_viewer: bool,
    pub two_side: bool,
    pub lights: Vec<GlLight>,
    pub positions: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    pub batches: Vec<Batch>,
}

/// A current desktop OpenGL compatibility context on Mesa's surfaceless EGL display. It is current
/// on the thread that made it; use it there only.
pub struct Gl {
    egl: Egl,
    gl: GlFns,
    display: EglDisplay,
    context: EglContext,
    // Unloading libEGL while the context lives would pull the code from under it: dropped last.
    _library: Library,
}

impl Gl {
    /// Opens libEGL, Mesa's surfaceless platform and a compatibility-profile context.
    pub fn new() -> Result<Gl, String> {
        // SAFETY: libEGL's initialisers are safe to run; every symbol is used with the signature
        // the EGL specification gives it.
        unsafe {
            let library =
                Library::new("libEGL.so.1").map_err(|e| format!("cannot load libEGL.so.1: {e}"))?;
            let egl = Egl::load(|name| {
                library
                    .get::<*const c_void>(name.to_bytes_with_nul())
                    .map(|s| *s)
                    .unwrap_or(std::ptr::null())
            })?;

            let client = (egl.eglQueryString)(std::ptr::null_mut(), EGL_EXTENSIONS);
            let client = if client.is_null() {
                String::new()
            } else {
                CStr::from_ptr(client).to_string_lossy().into_owned()
            };
            if !client.contains("EGL_MESA_platform_surfaceless") {
                return Err(format!(
                    "EGL has no EGL_MESA_platform_surfaceless (client extensions: {client:?})"
                ));
            }
            let get_platform_display =
                (egl.eglGetProcAddress)(c"eglGetPlatformDisplayEXT".as_ptr());
            if get_platform_display.is_null() {
                return Err("EGL has no eglGetPlatformDisplayEXT".into());
            }
            let get_platform_display: unsafe extern "system" fn(
                EglEnum,
                *mut c_void,
                *const EglInt,
            ) -> EglDisplay = std::mem::transmute(get_platform_display);
            let attributes = [EGL_NONE];
            let display = get_platform_display(
                EGL_PLATFORM_SURFACELESS_MESA,
                std::ptr::null_mut(),
                attributes.as_ptr(),
            );
            if display.is_null() {
                return Err(format!(
                    "no surfaceless EGL display (EGL error {:#x})",
                    (egl.eglGetError)()
                ));
            }
            let (mut major, mut minor) = (0, 0);
            if (egl.eglInitialize)(display, &mut major, &mut minor) == 0 {
                return Err(format!(
                    "eglInitialize failed (EGL error {:#x})",
                    (egl.eglGetError)()
                ));
            }
            match make_context(&egl, display) {
                Ok((context, gl)) => Ok(Gl {
                    egl,
                    gl,
                    display,
                    context,
                    _library: library,
                }),
                Err(e) => {
                    (egl.eglTerminate)(display);
                    Err(e)
                }
            }
        }
    }

    /// `GL_RENDERER` and `GL_VERSION`.
    pub fn renderer(&self) -> (String, String) {
        let read = |name| {
            // SAFETY: the context is current; glGetString returns null or a static string.
            unsafe {
                let s = (self.gl.glGetString)(name);
                if s.is_null() {
                    String::new()
                } else {
                    CStr::from_ptr(s.cast()).to_string_lossy().into_owned()
                }
            }
        };
        (read(GL_RENDERER), read(GL_VERSION))
    }

    /// Draws `frame` with the fixed-function pipeline, `samples` samples per pixel, and reads it
    /// back as tightly packed 8-bit RGB, top row first (flipped from GL's bottom-up rows).
    pub fn render(&self, frame: &GlFrame, samples: u32) -> Result<Vec<u8>, String> {
        self.check(frame)?;
        let targets = Targets::new(&self.gl, frame, samples)?;
        // SAFETY: the context is current on this thread and `targets`' framebuffer is bound;
        // every pointer handed to GL points into `frame` or a local that outlives the call that
        // reads it (client arrays are read by glDrawElements, before this function returns).
        let result = unsafe {
            self.draw(frame);
            let mut rgba = vec![0u8; frame.width as usize * frame.height as usize * 4];
            targets
                .read(&self.gl, &mut rgba)
                .map(|()| top_down_rgb(&rgba, frame.width))
        };
        targets.delete(&self.gl);
        result
    }

    /// Compiles `frame` into a display list drawn into a framebuffer of `samples` samples per
    /// pixel, as an OpenGL 1.x program replays a static scene: Mesa keeps the list's vertices in
    /// a buffer of its own, so a replay costs the lighting and rasterisation, not the upload.
    pub fn replay(&self, frame: &GlFrame, samples: u32) -> Result<Replay<'_>, String> {
        self.check(frame)?;
        let targets = Targets::new(&self.gl, frame, samples)?;
        // SAFETY: the context is current and `targets`' framebuffer is bound; client arrays are
        // dereferenced while the list compiles, before `frame` can go.
        unsafe {
            let list = (self.gl.glGenLists)(1);
            (self.gl.glNewList)(list, GL_COMPILE);
            self.draw(frame);
            (self.gl.glEndList)();
            let error = (self.gl.glGetError)();
            if list == 0 || error != 0 {
                targets.delete(&self.gl);
                return Err(format!("compiling the display list: GL error {error:#x}"));
            }
            Ok(Replay {
                gl: self,
                targets,
                list,
            })
        }
    }

    /// Whether GL can draw `frame` at all.
    fn check(&self, frame: &GlFrame) -> Result<(), String> {
        assert_eq!(frame.positions.len(), frame.normals.len());
        let mut max_lights = 0;
        // SAFETY: the context is current on this thread.
        unsafe { (self.gl.glGetIntegerv)(GL_MAX_LIGHTS, &mut max_lights) };
        if frame.lights.len() > max_lights as usize {
            return Err(format!(
                "{} lights, GL has {max_lights}",
                frame.lights.len()
            ));
        }
        Ok(())
    }

    /// # Safety
    /// The context is current and an FBO of `frame`'s size is bound.
    unsafe fn draw(&self, frame: &GlFrame) {
        // SAFETY: the caller's contract: this context is current on this thread and its entry points were loaded from it
        unsafe {
            let gl = &self.gl;
            (gl.glViewport)(0, 0, frame.width as i32, frame.height as i32);
            // Dithering (on by default) may add noise below one step at the framebuffer write; Mesa's
            // gallium drivers ignore it for 8-bit targets, but off it is, so the write is a plain
            // rounding as in lampa's encoder.
            (gl.glDisable)(GL_DITHER);
            (gl.glDisable)(GL_CULL_FACE);
            (gl.glEnable)(GL_DEPTH_TEST);
            (gl.glDepthFunc)(GL_LESS);
            let [r, g, b] = frame.background;
            (gl.glClearColor)(r, g, b, 1.0);
            (gl.glClearDepth)(1.0);
            (gl.glClear)(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);

            (gl.glMatrixMode)(GL_PROJECTION);
            (gl.glLoadMatrixf)(frame.projection.as_ptr());
            // Light positions and spot directions are transformed by the modelview current at
            // glLightfv: the identity, so the eye-space values given are stored as they are.
            (gl.glMatrixMode)(GL_MODELVIEW);
            (gl.glLoadIdentity)();

            (gl.glEnable)(GL_LIGHTING);
            (gl.glShadeModel)(GL_SMOOTH);
            // The view is a rotation, so unit normals stay unit; GL_NORMALIZE only removes the
            // rounding, as lampa's vertex shader normalises too.
            (gl.glEnable)(GL_NORMALIZE);
            (gl.glLightModelfv)(GL_LIGHT_MODEL_AMBIENT, frame.global_ambient.as_ptr());
            (gl.glLightModeli)(GL_LIGHT_MODEL_LOCAL_VIEWER, i32::from(frame.local_viewer));
            (gl.glLightModeli)(GL_LIGHT_MODEL_TWO_SIDE, i32::from(frame.two_side));
            // The context outlives a frame: lights a previous frame enabled must not stay on.
            let mut max_lights = 0;
            (gl.glGetIntegerv)(GL_MAX_LIGHTS, &mut max_lights);
            for i in 0..max_lights as u32 {
                (gl.glDisable)(GL_LIGHT0 + i);
            }
            for (i, light) in frame.lights.iter().enumerate() {
                let id = GL_LIGHT0 + i as u32;
                (gl.glEnable)(id);
                (gl.glLightfv)(id, GL_AMBIENT, light.ambient.as_ptr());
                (gl.glLightfv)(id, GL_DIFFUSE, light.diffuse.as_ptr());
                (gl.glLightfv)(id, GL_SPECULAR, light.specular.as_ptr());
                (gl.glLightfv)(id, GL_POSITION, light.position.as_ptr());
                (gl.glLightfv)(id, GL_SPOT_DIRECTION, light.spot_direction.as_ptr());
                (gl.glLightf)(id, GL_SPOT_CUTOFF, light.spot_cutoff);
                (gl.glLightf)(id, GL_SPOT_EXPONENT, light.spot_exponent);
                (gl.glLightf)(id, GL_CONSTANT_ATTENUATION, light.attenuation[0]);
                (gl.glLightf)(id, GL_LINEAR_ATTENUATION, light.attenuation[1]);
                (gl.glLightf)(id, GL_QUADRATIC_ATTENUATION, light.attenuation[2]);
            }
            (gl.glLoadMatrixf)(frame.modelview.as_ptr());

            (gl.glEnableClientState)(GL_VERTEX_ARRAY);
            (gl.glEnableClientState)(GL_NORMAL_ARRAY);
            (gl.glVertexPointer)(3, GL_FLOAT, 0, frame.positions.as_ptr().cast());
            (gl.glNormalPointer)(GL_FLOAT, 0, frame.normals.as_ptr().cast());
            for batch in &frame.batches {
                // glCullFace's default is GL_BACK and glFrontFace's GL_CCW, lampa's fronts.
                if batch.cull_back {
                    (gl.glEnable)(GL_CULL_FACE);
                } else {
                    (gl.glDisable)(GL_CULL_FACE);
                }
                for (face, m) in [(GL_FRONT, &batch.front), (GL_BACK, &batch.back)] {
                    (gl.glMaterialfv)(face, GL_AMBIENT, m.ambient.as_ptr());
                    (gl.glMaterialfv)(face, GL_DIFFUSE, m.diffuse.as_ptr());
                    (gl.glMaterialfv)(face, GL_SPECULAR, m.specular.as_ptr());
                    (gl.glMaterialfv)(face, GL_EMISSION, m.emission.as_ptr());
                    (gl.glMaterialf)(face, GL_SHININESS, m.shininess);
                }
                (gl.glDrawElements)(
                    GL_TRIANGLES,
                    batch.indices.len() as i32,
                    GL_UNSIGNED_INT,
                    batch.indices.as_ptr().cast(),
                );
            }
        }
    }
}

/// GL's 8-bit RGBA rows (bottom row first) as tightly packed RGB, top row first.
pub fn top_down_rgb(rgba: &[u8], width: u32) -> Vec<u8> {
    rgba.chunks_exact(width as usize * 4)
        .rev()
        .flat_map(|r| r.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]))
        .collect()
}

/// A display list and the framebuffer it draws into; see [`Gl::replay`].
pub struct Replay<'a> {
    gl: &'a Gl,
    targets: Targets,
    list: u32,
}

impl Replay<'_> {
    /// Draws the list and reads the frame into `rgba` as GL stores it: 8-bit RGBA, bottom row
    /// first. glReadPixels waits for the drawing, so on return the frame is finished.
    pub fn frame(&self, rgba: &mut [u8]) -> Result<(), String> {
        // SAFETY: the context is current on this thread and the list and framebuffer are ours.
        unsafe {
            (self.gl.gl.glBindFramebuffer)(GL_FRAMEBUFFER, self.targets.fbo);
            (self.gl.gl.glCallList)(self.list);
            self.targets.read(&self.gl.gl, rgba)
        }
    }
}

impl Drop for Replay<'_> {
    fn drop(&mut self) {
        // SAFETY: the context is current; the list and framebuffer were made by `Gl::replay`.
        unsafe { (self.gl.gl.glDeleteLists)(self.list, 1) };
        self.targets.delete(&self.gl.gl);
    }
}

/// A framebuffer object with colour (RGBA8) and depth renderbuffers, multisampled when asked,
/// and then a single-sample one it resolves into before reading.
struct Targets {
    fbo: u32,
    renderbuffers: Vec<u32>,
    /// With MSAA: the single-sample framebuffer of the resolve.
    resolve: Option<u32>,
    width: i32,
    height: i32,
}

impl Targets {
    /// Creates the framebuffer and leaves it bound.
    fn new(gl: &GlFns, frame: &GlFrame, samples: u32) -> Result<Targets, String> {
        let (w, h) = (frame.width as i32, frame.height as i32);
        // SAFETY: the context is current on this thread; the names are freshly generated.
        unsafe {
            let mut targets = Targets {
                fbo: 0,
                renderbuffers: Vec::new(),
                resolve: None,
                width: w,
                height: h,
            };
            let attach = |targets: &mut Targets, attachment: u32, format: u32, samples: u32| {
                let mut rb = 0;
                (gl.glGenRenderbuffers)(1, &mut rb);
                (gl.glBindRenderbuffer)(GL_RENDERBUFFER, rb);
                if samples > 1 {
                    (gl.glRenderbufferStorageMultisample)(
                        GL_RENDERBUFFER,
                        samples as i32,
                        format,
                        w,
                        h,
                    );
                } else {
                    (gl.glRenderbufferStorage)(GL_RENDERBUFFER, format, w, h);
                }
                (gl.glFramebufferRenderbuffer)(GL_FRAMEBUFFER, attachment, GL_RENDERBUFFER, rb);
                targets.renderbuffers.push(rb);
            };
            if samples > 1 {
                let mut fbo = 0;
                (gl.glGenFramebuffers)(1, &mut fbo);
                (gl.glBindFramebuffer)(GL_FRAMEBUFFER, fbo);
                targets.resolve = Some(fbo);
                attach(&mut targets, GL_COLOR_ATTACHMENT0, GL_RGBA8, 1);
            }
            let status = (gl.glCheckFramebufferStatus)(GL_FRAMEBUFFER);
            (gl.glGenFramebuffers)(1, &mut targets.fbo);
            (gl.glBindFramebuffer)(GL_FRAMEBUFFER, targets.fbo);
            attach(&mut targets, GL_COLOR_ATTACHMENT0, GL_RGBA8, samples);
            attach(
                &mut targets,
                GL_DEPTH_ATTACHMENT,
                GL_DEPTH_COMPONENT24,
                samples,
            );
            let main_status = (gl.glCheckFramebufferStatus)(GL_FRAMEBUFFER);
            if main_status != GL_FRAMEBUFFER_COMPLETE
                || (samples > 1 && status != GL_FRAMEBUFFER_COMPLETE)
            {
                targets.delete(gl);
                return Err(format!(
                    "framebuffer incomplete: {main_status:#x} (resolve: {status:#x})"
                ));
            }
            Ok(targets)
        }
    }

    /// Resolves (with MSAA) and reads the colour as 8-bit RGBA rows, bottom row first.
    ///
    /// # Safety
    /// The context is current and this framebuffer is bound; `rgba` holds width * height * 4.
    unsafe fn read(&self, gl: &GlFns, rgba: &mut [u8]) -> Result<(), String> {
        assert_eq!(rgba.len(), (self.width * self.height * 4) as usize);
        // SAFETY: the caller keeps the context current and this framebuffer bound; `rgba`
        // holds the whole frame (checked above).
        unsafe {
            if let Some(resolve) = self.resolve {
                (gl.glBindFramebuffer)(GL_READ_FRAMEBUFFER, self.fbo);
                (gl.glBindFramebuffer)(GL_DRAW_FRAMEBUFFER, resolve);
                let (w, h) = (self.width, self.height);
                (gl.glBlitFramebuffer)(0, 0, w, h, 0, 0, w, h, GL_COLOR_BUFFER_BIT, GL_NEAREST);
                (gl.glBindFramebuffer)(GL_FRAMEBUFFER, resolve);
            }
            (gl.glPixelStorei)(GL_PACK_ALIGNMENT, 1);
            (gl.glReadPixels)(
                0,
                0,
                self.width,
                self.height,
                GL_RGBA,
                GL_UNSIGNED_BYTE,
                rgba.as_mut_ptr().cast(),
            );
            (gl.glBindFramebuffer)(GL_FRAMEBUFFER, self.fbo);
            match (gl.glGetError)() {
                0 => Ok(()),
                error => Err(format!("GL error {error:#x}")),
            }
        }
    }

    fn delete(&self, gl: &GlFns) {
        // SAFETY: the context is current; deleting names GL made (or 0) is always allowed.
        unsafe {
            (gl.glBindFramebuffer)(GL_FRAMEBUFFER, 0);
            (gl.glDeleteRenderbuffers)(
                self.renderbuffers.len() as i32,
                self.renderbuffers.as_ptr(),
            );
            (gl.glDeleteFramebuffers)(1, &self.fbo);
            if let Some(resolve) = self.resolve {
                (gl.glDeleteFramebuffers)(1, &resolve);
            }
        }
    }
}

impl Drop for Gl {
    fn drop(&mut self) {
        // SAFETY: the display was initialised by `new`; the context, if any, is ours.
        unsafe {
            (self.egl.eglMakeCurrent)(
                self.display,
                std::ptr::null_mut(),
                std::ptr::null_mut(),
                std::ptr::null_mut(),
            );
            if !self.context.is_null() {
                (self.egl.eglDestroyContext)(self.display, self.context);
            }
            (self.egl.eglTerminate)(self.display);
        }
    }
}

/// Creates a compatibility-profile context on `display`, makes it current without a surface and
/// loads the GL entry points through it.
///
/// # Safety
/// `display` is an initialised EGL display of `egl`.
unsafe fn make_context(egl: &Egl, display: EglDisplay) -> Result<(EglContext, GlFns), String> {
    // SAFETY: the caller's contract: `egl` was loaded from a live library and `display` was initialised by it
    unsafe {
        if (egl.eglBindAPI)(EGL_OPENGL_API) == 0 {
            return Err("eglBindAPI(EGL_OPENGL_API) failed: no desktop OpenGL".into());
        }
        let config_attributes = [
            EGL_SURFACE_TYPE,
            EGL_PBUFFER_BIT,
            EGL_RENDERABLE_TYPE,
            EGL_OPENGL_BIT,
            EGL_RED_SIZE,
            8,
            EGL_GREEN_SIZE,
            8,
            EGL_BLUE_SIZE,
            8,
            EGL_NONE,
        ];
        let mut config: EglConfig = std::ptr::null_mut();
        let mut count = 0;
        if (egl.eglChooseConfig)(
            display,
            config_attributes.as_ptr(),
            &mut config,
            1,
            &mut count,
        ) == 0
            || count < 1
        {
            return Err("no EGL config for desktop OpenGL".into());
        }
        // No profile attribute: a compatibility context, with the fixed-function pipeline.
        let context_attributes = [EGL_NONE];
        let context = (egl.eglCreateContext)(
            display,
            config,
            std::ptr::null_mut(),
            context_attributes.as_ptr(),
        );
        if context.is_null() {
            return Err(format!(
                "eglCreateContext failed (EGL error {:#x})",
                (egl.eglGetError)()
            ));
        }
        // EGL_KHR_surfaceless_context: current without a surface; the drawing goes into an FBO.
        if (egl.eglMakeCurrent)(display, std::ptr::null_mut(), std::ptr::null_mut(), context) == 0 {
            let error = (egl.eglGetError)();
            (egl.eglDestroyContext)(display, context);
            return Err(format!(
                "eglMakeCurrent without a surface failed (EGL error {error:#x})"
            ));
        }
        // Mesa's eglGetProcAddress answers for core and legacy GL functions alike.
        let get = egl.eglGetProcAddress;
        match GlFns::load(|name| get(name.as_ptr())) {
            Ok(gl) => Ok((context, gl)),
            Err(e) => {
                (egl.eglMakeCurrent)(
                    display,
                    std::ptr::null_mut(),
                    std::ptr::null_mut(),
                    std::ptr::null_mut(),
                );
                (egl.eglDestroyContext)(display, context);
                Err(e)
            }
        }
    }
}
