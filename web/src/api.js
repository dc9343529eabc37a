// The server's REST API: the token from the login form, errors as readable messages, jobs.

const TOKEN_KEY = "voyageur.token";

export class ApiError extends Error {
  constructor(status, detail) {
    super(ApiError.describe(status, detail));
    this.status = status;
  }

  // FastAPI reports validation errors as a list of {loc, msg}: name the field.
  static describe(status, detail) {
    if (Array.isArray(detail)) {
      return detail
        .map((d) => `${(d.loc || []).filter((p) => p !== "body").join(".") || "request"}: ${d.msg}`)
        .join("; ");
    }
    if (typeof detail === "string") return detail;
    return `the server answered ${status}`;
  }
}

export class Api {
  constructor() {
    this.token = localStorage.getItem(TOKEN_KEY) || "";
  }

  setToken(token) {
    this.token = token.trim();
    if (this.token) localStorage.setItem(TOKEN_KEY, this.token);
    else localStorage.removeItem(TOKEN_KEY);
  }

  headers(json) {
    const headers = {};
    if (this.token) headers.Authorization = `Bearer ${this.token}`;
    if (json) headers["Content-Type"] = "application/json";
    return headers;
  }

  async request(method, path, body) {
    let response;
    try {
      response = await fetch(path, {
        method,
        headers: this.headers(body !== undefined),
        body: body === undefined ? undefined : JSON.stringify(body),
      });
    } catch (error) {
      throw new ApiError(0, `cannot reach the server (${error.message})`);
    }
    if (response.status === 204) return null;
    const type = response.headers.get("content-type") || "";
    const data = type.includes("json") ? await response.json() : await response.text();
    if (!response.ok) throw new ApiError(response.status, data && data.detail !== undefined ? data.detail : data);
    return data;
  }

  get(path) { return this.request("GET", path); }
  post(path, body = {}) { return this.request("POST", path, body); }
  put(path, body) { return this.request("PUT", path, body); }
  delete(path) { return this.request("DELETE", path); }

  // An image or file behind the token, as an object URL the page can use.
  async blobUrl(path) {
    const response = await fetch(path, { headers: this.headers(false) });
    if (!response.ok) throw new ApiError(response.status, await response.text());
    return URL.createObjectURL(await response.blob());
  }

  async download(path, filename) {
    const url = await this.blobUrl(path);
    const a = document.createElement("a");
    a.href = url;
    a.download = filename;
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10_000);
  }

  // Poll a job until it ends; `onProgress(job)` sees every state on the way. Polls every
  // 100 ms for the first 2 s (a plan is often done in one), then every `intervalMs`.
  async waitJob(id, onProgress = () => {}, intervalMs = 500) {
    const began = performance.now();
    for (;;) {
      const job = await this.get(`/v1/jobs/${id}`);
      onProgress(job);
      if (["succeeded", "failed", "cancelled"].includes(job.status)) return job;
      const delay = performance.now() - began < 2000 ? 100 : intervalMs;
      await new Promise((resolve) => setTimeout(resolve, delay));
    }
  }
}

export const api = new Api();
