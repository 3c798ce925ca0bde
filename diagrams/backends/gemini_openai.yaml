# Gemini through its OpenAI-compatible endpoint. Key: export GEMINI_API_KEY=...
provider: gemini_openai
base_url: https://generativelanguage.googleapis.com/v1beta/openai
model: gemini-2.5-flash
api_key_env: GEMINI_API_KEY
effort: low            # reasoning_effort (Google maps it to a thinking budget)
image_size: 512        # longest side of each camera frame sent (pixels); null keeps it
jpeg_quality: 90
timeout_s: 120
max_retries: 4         # on 408/409/425/429/5xx and connection errors, with backoff
max_tokens: 1024       # floor for the answer budget (thinking budget comes on top)
temperature: null      # null: the provider's default
# Prices in USD per million tokens, for cost_usd in the logs. Fill them in
# from https://ai.google.dev/gemini-api/docs/pricing; null reports the cost as unknown.
price_input_per_mtok: null
price_output_per_mtok: null
